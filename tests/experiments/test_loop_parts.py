"""The training loop's parts on their own: Updater, RunCheckpoint (and its old layout)."""

from __future__ import annotations

import csv
import logging

import pytest
import torch
from tiny_runs import die_at_batch

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import load_run_checkpoint, save_run_checkpoint
from torchrl_sosf.experiments.config import TrainConfig
from torchrl_sosf.experiments.loop import run
from torchrl_sosf.experiments.update import NonFiniteUpdate, Updater

logging.getLogger("torchrl").setLevel(logging.WARNING)


def _parts(scheme: str):
    cfg = TrainConfig()
    cfg.optim.update_scheme = scheme
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, num_envs=8, seed=0)
    model = builders.make_model(cfg, env)
    loss = builders.make_loss(cfg, model)
    optimizers = builders.make_optimizers(cfg, loss, 1e-2)
    batch = env.rollout(16, model, break_when_any_done=False).reshape(-1)
    return loss, optimizers, batch


def _snapshot(loss):
    return {n: p.detach().clone() for n, p in loss.named_parameters()}


def test_alternating_updates_take_turns_and_step_only_their_group():
    loss, optimizers, batch = _parts("alternating")
    groups = loss.parameter_groups()
    update = Updater(loss, optimizers, max_grad_norm=1.0)
    names = {id(p): n for n, p in loss.named_parameters()}
    for step, group in enumerate(["features", "successor", "features"]):
        before = _snapshot(loss)
        out = update(batch, step=step)
        changed = {n for n, p in loss.named_parameters() if not torch.equal(p, before[n])}
        assert changed == {names[id(p)] for p in groups[group]}, (step, group)
        assert set(loss.GROUP_LOSSES[group]) <= set(out.keys())


def test_nonfinite_loss_changes_nothing_and_a_bad_gradient_is_cleared(monkeypatch):
    loss, optimizers, batch = _parts("joint")
    update = Updater(loss, optimizers, max_grad_norm=None)
    before = _snapshot(loss)
    bad = batch.clone()
    bad["next", "reward"][0] = float("nan")
    with pytest.raises(NonFiniteUpdate, match="non-finite loss: loss_") as err:
        update(bad, step=0)
    assert not err.value.fatal
    assert all(torch.equal(p, before[n]) for n, p in loss.named_parameters())

    def nan_backward(self, *args, **kwargs):  # a gradient that overflows
        orig(self, *args, **kwargs)
        next(p for p in loss.parameters() if p.grad is not None).grad.fill_(float("inf"))

    orig = torch.Tensor.backward
    monkeypatch.setattr(torch.Tensor, "backward", nan_backward)
    with pytest.raises(NonFiniteUpdate, match=r"non-finite gradient \(norm inf\)"):
        update(batch, step=0)
    assert all(p.grad is None for p in loss.parameters())
    assert all(torch.equal(p, before[n]) for n, p in loss.named_parameters())


def _small(out, total, **extra):
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend, cfg.seed = str(out), False, "none", 4
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = total, 256
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 128, 4, 5  # every batch
    cfg.checkpoint_interval_frames = 256
    for k, v in extra.items():
        setattr(cfg, k, v)
    return cfg


def _rows(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("train/fps")
    return rows


def test_metrics_rows_say_which_evaluation_they_repeat(tmp_path):
    """eval/frames: the frames at the evaluation whose results a row's eval/ columns hold
    (they repeat the latest one until the next); the last batch is always evaluated."""
    cfg = _small(tmp_path, 768)
    cfg.eval.interval_frames = 256
    rows = _rows(run(cfg).metrics)
    assert [r["frames"] for r in rows] == ["128", "256", "384", "512", "640", "768"]
    assert [r["eval/frames"] for r in rows] == ["nan", "256", "256", "512", "512", "768"]
    assert (
        rows[0]["eval/reward_per_step"] == "nan"
        and rows[2]["eval/reward_per_step"] == (rows[1]["eval/reward_per_step"])
    )


def test_a_checkpoint_of_the_old_layout_resumes_like_the_new_one(tmp_path, monkeypatch):
    ref = run(_small(tmp_path / "ref", 768))
    die_at_batch(monkeypatch, 4)  # the run dies after collecting batch 4 (frame 512)
    with pytest.raises(KeyboardInterrupt):
        run(_small(tmp_path / "old", 768))
    monkeypatch.undo()
    state = load_run_checkpoint(tmp_path / "old")
    assert state["frames"] == 256
    assert {"model", "loss", "optimizers", "resume", "rng", "collector"} <= set(state)
    # the layout before RunCheckpoint: RNG and collector states inside "resume", counters
    # only at the top level, episodes without the goal flag
    r = state["resume"]
    r.update(state.pop("rng"))
    r.update(state.pop("collector"))
    del r["frames"], r["updates"], r["eval_goal_reached"], r["eval_frames"]
    r["episodes"]["ended"] = [e[:2] for e in r["episodes"]["ended"]]
    buffer = builders.make_replay_buffer(_small(tmp_path, 768))
    load_run_checkpoint(tmp_path / "old", buffer)
    save_run_checkpoint(tmp_path / "old", state, buffer)
    got = run(_small(tmp_path / "old", 768, resume=True))
    # identical training; only the goal rate of the episodes that ended before the
    # checkpoint is unknown to the old layout
    skip = {"train/goal_reached", "eval/goal_reached"}
    rows, expected = _rows(got.metrics), _rows(ref.metrics)
    assert len(rows) == len(expected) == 6
    assert [{k: v for k, v in a.items() if k not in skip} for a in rows] == [
        {k: v for k, v in b.items() if k not in skip} for b in expected
    ]
    assert got.score == ref.score
    a = torch.load(ref.checkpoint, weights_only=False)
    b = torch.load(got.checkpoint, weights_only=False)
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_a_run_with_n_step_returns_stores_them_and_bootstraps_loss_q_from_them(
    tmp_path, monkeypatch
):
    """loss.n_steps=4: the collector's NStepReturns fills the buffer's n_step entries
    (windows of at most 4 steps, cut at episode ends and batch ends), and the run's
    loss reads them (q_n_step)."""
    made = {}
    real_buffer, real_loss = builders.make_replay_buffer, builders.make_loss

    def buffer(*args, **kwargs):
        made["buffer"] = real_buffer(*args, **kwargs)
        return made["buffer"]

    def loss(*args, **kwargs):
        made["loss"] = real_loss(*args, **kwargs)
        return made["loss"]

    monkeypatch.setattr(builders, "make_replay_buffer", buffer)
    monkeypatch.setattr(builders, "make_loss", loss)
    cfg = _small(tmp_path, 512)
    cfg.loss.n_steps, cfg.loss.q_td_weight = 4, 1.0
    rows = _rows(run(cfg).metrics)
    assert made["loss"].q_n_step and float(rows[-1]["train/loss_q"]) > 0
    stored = made["buffer"][:]
    steps = stored["n_step", "steps"].squeeze(-1)
    assert steps.max() == 4 and steps.min() >= 1 and (steps < 4).any()
    # a transition that ends its episode is its own, one-step, terminal window
    term = stored["next", "terminated"].squeeze(-1)
    assert term.sum() >= 1, int(term.sum())  # 2 goals reached in this seeded run
    assert (steps[term] == 1).all() and stored["n_step", "terminated"].squeeze(-1)[term].all()
    one = steps == 1  # a one-step window: its entries are the one-step transition's
    torch.testing.assert_close(
        stored["n_step", "observation"][one], stored["next", "observation"][one]
    )


def test_a_doom_buffer_stores_n_step_pixels_as_uint8_and_samples_floats():
    from tensordict import TensorDict

    cfg = TrainConfig()
    cfg.env.name, cfg.loss.n_steps, cfg.loss.q_td_weight = "doom", 4, 1.0
    cfg.optim.batch_size = 4
    buffer = builders.make_replay_buffer(cfg)
    pixels = torch.full((8, 12, 84, 84), 255, dtype=torch.uint8)
    buffer.extend(
        TensorDict(
            {
                "pixels": pixels,
                ("next", "pixels"): pixels,
                ("n_step", "pixels"): pixels // 5,
                ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool),
            },
            [8],
        )
    )
    assert buffer.storage._storage["n_step", "pixels"].dtype == torch.uint8
    sample = buffer.sample()
    assert sample["n_step", "pixels"].dtype == torch.float32
    torch.testing.assert_close(sample["n_step", "pixels"].max().item(), 0.2)
