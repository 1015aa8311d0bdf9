"""Scale-out on TorchRL's collectors: worker processes and a local Ray cluster.

Weights (and the exploration buffers, i.e. epsilon) must reach the workers: the check
reads them back from what the workers computed. Each batch holds the workers'
``action_value`` outputs; after ``update_policy_weights_()`` they must equal the new local
model's on the same observations, and with ``eps = 0`` every action must be greedy.
"""

from __future__ import annotations

import json

import pytest
import torch
from tiny_runs import set_fields

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import TrainConfig
from torchrl_sosf.experiments.loop import run

# worker processes / Ray actors start in ~10-20 s each on 2 shared cores: CI's slow pass
pytestmark = pytest.mark.slow


def _cfg(out=None, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 8, 64
    cfg.collector.total_frames, cfg.collector.init_random_frames = 512, 128
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    cfg.checkpoint_interval_frames = 256
    cfg.collector.num_workers = 2
    set_fields(cfg, overrides)
    return cfg


def _worker_outputs_follow_the_weights(backend: str) -> None:
    cfg = _cfg(**{"collector.backend": backend})
    env = builders.make_env(cfg.env, seed=0)
    model = builders.make_model(cfg, env)
    policy, explore = builders.make_exploration(cfg, model)
    collector = builders.make_collector(cfg, None, policy, total_frames=64 * 12, seed=0)

    def matches(data) -> bool:
        if backend == "ray":  # [workers, envs per worker, time]
            assert data.shape[:2] == (2, 4)
        data = data.reshape(-1, data.shape[-1]) if data.batch_dims > 2 else data
        with torch.no_grad():
            local = model(data.select("observation").clone())["action_value"]
        return torch.allclose(local, data["action_value"], atol=1e-5)

    def greedy(data) -> bool:
        return bool((data["action"].argmax(-1) == data["action_value"].argmax(-1)).all())

    try:
        seen = []
        for i, data in enumerate(collector):
            seen.append((matches(data), greedy(data)))
            if i == 1:
                assert all(m for m, _ in seen) and not any(g for _, g in seen)  # eps = 1 at first
                explore.eps.fill_(0.0)
                with torch.no_grad():
                    for p in model.parameters():
                        p.mul_(1.5)
                collector.update_policy_weights_()
                seen = []
            if i == 7:
                break
    finally:
        collector.shutdown()
    assert len(seen) == 6, seen
    fresh = [m and g for m, g in seen]
    if backend == "multi_async":
        # each of the 2 async workers may hand in one batch collected before the update, in
        # any order (seen once: fresh, stale, fresh, ...); the last ones must be fresh
        assert fresh.count(False) <= 2 and all(fresh[-2:]), seen
    else:
        assert all(fresh), seen  # synchronous: every batch after the update is fresh


@pytest.mark.parametrize("backend", ["multi_sync", "multi_async"])
def test_worker_processes_receive_weights_and_epsilon(backend):
    _worker_outputs_follow_the_weights(backend)


def test_training_with_worker_processes(tmp_path):
    result = run(_cfg(tmp_path, **{"collector.backend": "multi_sync"}))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 512 and summary["updates"] == 2 * 7
    assert result.score < 0 and (tmp_path / "checkpoint.pt").is_file()


def test_local_ray_cluster_trains_and_syncs_weights(tmp_path):
    ray = pytest.importorskip("ray", reason="needs the ray extra")
    try:
        result = run(_cfg(tmp_path, **{"collector.backend": "ray"}))
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["frames"] == 512 and summary["updates"] == 2 * 7
        assert result.score < 0
        _worker_outputs_follow_the_weights("ray")
    finally:
        ray.shutdown()
