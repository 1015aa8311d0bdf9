"""Multi-task training and GPI transfer runs (model.num_policies, transfer.gpi): wiring and resume."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tiny_runs import die_at_batch, tiny_config

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate
from torchrl_sosf.experiments.loop import run
from torchrl_sosf.modules import GPIPolicy


def _cfg(out: Path, **overrides) -> TrainConfig:
    # task-free state: the model reads the (x, y) position and a task id
    task_free = {"model.num_policies": 4, "model.observation_key": "position"}
    return tiny_config(out, **{**task_free, **overrides})


def _same_checkpoints(a: Path, b: Path) -> None:
    a, b = torch.load(a, weights_only=False), torch.load(b, weights_only=False)
    for part in ("model", "loss"):
        assert a[part].keys() == b[part].keys()
        assert all(torch.equal(a[part][k], b[part][k]) for k in a[part]), part


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return run(_cfg(tmp_path_factory.mktemp("train")))


def test_multitask_train_run_shapes(trained):
    state = torch.load(trained.checkpoint, weights_only=False)
    assert state["model"]["reward.o"].shape == (4, 8)  # one row per train goal
    assert state["model"]["encoder.0.weight"].shape == (8, 2)  # reads the (x, y) position
    assert state["config"]["model"]["num_policies"] == 4
    assert state["config"]["loss"]["terminal"] == "stop"  # the default


def test_multitask_train_resume_matches_uninterrupted_run(tmp_path, trained, monkeypatch):
    die_at_batch(monkeypatch, 5)  # dies at frame 640; the checkpoint is at 512
    with pytest.raises(KeyboardInterrupt):
        run(_cfg(tmp_path))  # a new run; the second call resumes it
    monkeypatch.undo()
    got = run(_cfg(tmp_path, resume=True))
    assert got.score == trained.score and got.eval_score == trained.eval_score
    _same_checkpoints(got.checkpoint, trained.checkpoint)


@pytest.mark.parametrize("gpi", [True, False])
def test_transfer_adds_test_rows_acts_with_gpi_and_resumes(tmp_path, trained, monkeypatch, gpi):
    overrides = {
        "mode": "transfer",
        "env.goals": "test",
        "transfer.checkpoint": str(trained.checkpoint),
        "transfer.gpi": gpi,
    }
    ref = run(_cfg(tmp_path / "ref", **overrides))
    before = torch.load(trained.checkpoint, weights_only=False)["model"]
    after = torch.load(ref.checkpoint, weights_only=False)["model"]
    assert after["reward.o"].shape == (8, 8)  # rows 4..7 for the test goals
    torch.testing.assert_close(after["reward.o"][:4], before["reward.o"])  # kept
    assert not torch.equal(after["reward.o"][4:], torch.full((4, 8), 0.1))  # learned
    for k in before:  # everything else frozen
        if not k.startswith("reward."):
            assert torch.equal(before[k], after[k]), k

    die_at_batch(monkeypatch, 4)
    with pytest.raises(KeyboardInterrupt):
        run(_cfg(tmp_path / "run", **overrides))  # a new run; the second call resumes it
    monkeypatch.undo()
    got = run(_cfg(tmp_path / "run", resume=True, **overrides))
    assert got.score == ref.score and got.eval_score == ref.eval_score
    _same_checkpoints(got.checkpoint, ref.checkpoint)


def test_make_actor_and_exploration_of_a_transfer(trained):
    cfg = _cfg(Path("."), mode="transfer", **{"env.goals": "test"})
    env = builders.make_env(cfg.env, num_envs=2, seed=0)
    model = builders.make_model(cfg, env)
    model.load_state_dict(torch.load(trained.checkpoint, weights_only=False)["model"])
    builders.make_loss(cfg, model, env=env)
    policy, explore = builders.make_exploration(cfg, model)
    assert isinstance(policy.module[0], GPIPolicy) and policy.module[0].policy_of_task is None
    cfg.exploration.kind = "lambda_uniform"
    policy, explore = builders.make_exploration(cfg, model)
    td = policy(env.reset())
    assert td["gpi_index"].shape == (2, 4) and "task_id" in explore.in_keys
    cfg.mode = "train"  # training a multi-task model: the operator, no GPI
    assert builders.make_actor(cfg, model) is model


def test_bad_multitask_configs():
    cfg = TrainConfig()
    cfg.model.num_policies = 0
    with pytest.raises(ConfigError, match="model.num_policies must be a positive integer or null"):
        validate(cfg)
    cfg.model.num_policies = 9  # Axes has 8 task ids
    with pytest.raises(ConfigError, match="model.num_policies must be <= the env's 8 task ids"):
        builders.make_model(cfg, builders.make_env(cfg.env, num_envs=2))
    cfg.model.num_policies, cfg.model.observation_key = 4, "goal_xy"
    with pytest.raises(ConfigError, match="model.observation_key must name an entry"):
        builders.make_model(cfg, builders.make_env(cfg.env, num_envs=2))
    cfg.model.num_policies, cfg.model.observation_key = None, "observation"
    cfg.loss.terminal = "never"
    with pytest.raises(ConfigError, match=r"loss.terminal must be one of \('stop', 'absorbing'\)"):
        validate(cfg)
