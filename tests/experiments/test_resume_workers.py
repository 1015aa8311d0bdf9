"""Resume with worker collectors (``multi_sync``, ``multi_async``, ``ray``).

Not bit for bit (docs/scaling.md): the workers' env states and RNGs live in their
processes and are not checkpointed, so the transitions after a resume differ from an
uninterrupted run's. What must hold, and is checked here against an uninterrupted run of
the same backend: the same rows (frames, updates, epsilon: nothing lost, nothing twice),
the same totals, the rows before the crash's checkpoint unchanged, and the workers acting
with the restored weights from the first batch after the resume (a worker that kept its
freshly built weights would act with the untrained initial model).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from tiny_runs import die_at_batch, set_fields

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import TrainConfig
from torchrl_sosf.experiments.loop import run

# worker processes / Ray actors start in ~10-20 s each on 2 shared cores: CI's slow pass
pytestmark = pytest.mark.slow

BATCH = 64
# deterministic functions of the frame count: equal to the uninterrupted run's on every row
SCHEDULE = ("frames", "updates", "train/epsilon")


def _cfg(out: Path, backend: str, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 8, BATCH
    cfg.collector.total_frames, cfg.collector.init_random_frames = 768, 128
    cfg.collector.backend, cfg.collector.num_workers = backend, 2
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.exploration.annealing_frames = 512
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    cfg.checkpoint_interval_frames = 256
    set_fields(cfg, overrides)
    return cfg


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("train/fps")
    return rows


class _FirstBatches:
    """The collector, recording the ``action_value`` the workers computed per batch."""

    def __init__(self, collector, seen: list) -> None:
        self._collector, self._seen = collector, seen

    def __iter__(self):
        for data in self._collector:
            flat = data.reshape(-1, data.shape[-1]) if data.batch_dims > 2 else data
            self._seen.append(flat.select("observation", "action_value").clone())
            yield data

    def __getattr__(self, name):
        return getattr(self._collector, name)


@pytest.mark.parametrize("backend", ["multi_sync", "multi_async", "ray"])
def test_crash_and_resume_with_workers_continues_the_run(tmp_path, monkeypatch, backend):
    if backend == "ray":
        ray = pytest.importorskip("ray", reason="needs the ray extra")
    try:
        _crash_and_resume(tmp_path, monkeypatch, backend)
    finally:
        if backend == "ray":
            ray.shutdown()


def _crash_and_resume(tmp_path: Path, monkeypatch, backend: str) -> None:
    ref = run(_cfg(tmp_path / "ref", backend))
    make_buffer, make_collector = builders.make_replay_buffer, builders.make_collector
    die_at_batch(monkeypatch, 7)  # after the checkpoint of frame 256, before 512
    with pytest.raises(KeyboardInterrupt):
        run(_cfg(tmp_path / "run", backend))  # a new run; the second call resumes it
    saved = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert saved["frames"] == 256 and saved["updates"] == 2 * 3
    before = _rows(tmp_path / "run" / "metrics.csv")

    seen: list = []
    monkeypatch.setattr(builders, "make_replay_buffer", make_buffer)
    monkeypatch.setattr(
        builders, "make_collector", lambda *a, **k: _FirstBatches(make_collector(*a, **k), seen)
    )
    got = run(_cfg(tmp_path / "run", backend, resume=True))

    rows, ref_rows = (
        _rows(tmp_path / "run" / "metrics.csv"),
        _rows(tmp_path / "ref" / "metrics.csv"),
    )
    assert [[r[k] for k in SCHEDULE] for r in rows] == [[r[k] for k in SCHEDULE] for r in ref_rows]
    assert rows[:4] == before[:4]  # the 4 rows of the checkpoint were kept as written
    assert got.frames == ref.frames == 768
    a = json.loads((tmp_path / "ref" / "summary.json").read_text())
    b = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert a["updates"] == b["updates"] == 2 * 11
    # the workers act with the restored weights from the first batch on
    cfg = _cfg(tmp_path / "check", backend)
    model = builders.make_model(cfg, builders.make_env(cfg.env, num_envs=1, seed=0))
    fresh = [p.clone() for p in model.parameters()]
    model.load_state_dict(saved["model"])
    assert any(not torch.equal(p, q) for p, q in zip(fresh, model.parameters()))
    first = seen[0]
    with torch.no_grad():
        expected = model(first.select("observation").clone())["action_value"]
    torch.testing.assert_close(first["action_value"], expected, rtol=1e-5, atol=1e-5)
