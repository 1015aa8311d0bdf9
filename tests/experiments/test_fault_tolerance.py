"""Crashed / hung simulators are restarted; non-finite losses stop or skip; no lost checkpoint."""

from __future__ import annotations

import glob
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_runs import set_fields
from torchrl.envs.utils import check_env_specs

from torchrl_sosf.envs import AxesEnv, RestartingEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import load_run_checkpoint
from torchrl_sosf.experiments.config import TrainConfig
from torchrl_sosf.experiments.loop import NonFiniteError, run
from torchrl_sosf.objectives import SecondOrderSFLoss


class CrashingAxes(AxesEnv):
    """A real Axes env whose ``step`` raises (or hangs) at chosen global step counts."""

    calls = 0  # shared by all instances: a rebuilt env continues the count

    def __init__(self, *args, crash_at=(), hang_at=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.crash_at, self.hang_at = set(crash_at), set(hang_at)

    def _step(self, tensordict):
        type(self).calls += 1
        if type(self).calls in self.crash_at:
            raise RuntimeError("simulated simulator crash")
        if type(self).calls in self.hang_at:
            time.sleep(1.0)
        return super()._step(tensordict)


@pytest.fixture(autouse=True)
def _reset_calls():
    CrashingAxes.calls = 0


def test_step_crash_restarts_the_env_and_flags_one_transition():
    built = []

    def factory():
        built.append(CrashingAxes(batch_size=(3,), seed=len(built), crash_at={4}))
        return built[-1]

    env = RestartingEnv(factory)
    check_env_specs(env)  # the spec (with "env_restarted") matches what the env returns
    CrashingAxes.calls = 0
    td = env.rollout(8, break_when_any_done=False)
    flags = td["next", "env_restarted"].squeeze(-1)
    assert env.restarts == 1 and len(built) == 2  # the first env and its replacement
    assert flags[:, 3].all() and flags.sum() == 3
    assert td["next", "truncated"][:, 3].all() and not td["next", "terminated"][:, 3].any()
    assert (td["next", "reward"][:, 3] == 0).all()
    # the collector reset after the interrupted step: a new episode starts at step 4
    assert (td["elapsed_steps"][:, 4] == 0).all() and (td["elapsed_steps"][:, 5] == 1).all()
    assert env.base_env is built[-1]


def test_hung_step_times_out_and_the_env_is_rebuilt():
    env = RestartingEnv(
        lambda: CrashingAxes(batch_size=(2,), seed=0, hang_at={3}), step_timeout=0.2
    )
    start = time.perf_counter()
    td = env.rollout(5, break_when_any_done=False)
    assert time.perf_counter() - start < 0.9  # did not wait for the 1 s hang
    assert env.restarts == 1 and td["next", "env_restarted"][:, 2].all()
    assert td["next", "env_restarted"].sum() == 2


def test_too_many_crashes_reraise_with_the_limit_named():
    env = RestartingEnv(
        lambda: CrashingAxes(batch_size=(2,), seed=0, crash_at=set(range(1, 100))),
        max_restarts=2,
    )
    with pytest.raises(RuntimeError, match="more than max_restarts=2 times") as info:
        env.rollout(5, break_when_any_done=False)
    assert "simulated simulator crash" in str(info.value)


def _cfg(out: Path, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 8, 64
    cfg.collector.total_frames, cfg.collector.init_random_frames = 640, 128
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    cfg.checkpoint_interval_frames = 128
    set_fields(cfg, overrides)
    return cfg


def test_training_survives_injected_crashes_and_keeps_its_checkpoint(tmp_path, monkeypatch):
    make_env = builders.make_env

    def crashing_env(cfg, *, num_envs=None, seed=None, device=None):
        if num_envs is not None:  # the evaluation env
            return make_env(cfg, num_envs=num_envs, seed=seed, device=device)
        return RestartingEnv(
            lambda: CrashingAxes(
                batch_size=(cfg.num_envs,),
                seed=seed,
                variant=cfg.variant,
                goals=cfg.goals,
                max_steps=cfg.max_steps,
                crash_at={20, 50},
            )
        )

    monkeypatch.setattr(builders, "make_env", crashing_env)
    result = run(_cfg(tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 640 and summary["updates"] == 2 * 9
    assert summary["env_restarted_transitions"] == 2 * 8  # two crashes x 8 envs
    buffer = builders.make_replay_buffer(_cfg(tmp_path))
    state = load_run_checkpoint(tmp_path, buffer)
    assert state["frames"] == 640 and len(buffer) == 640 - 16  # interrupted steps left out
    assert not buffer[:]["next", "env_restarted"].any()
    assert result.score < 0  # the dropped zero rewards did not enter the score


def _children() -> list[int]:
    return [
        int(pid)
        for f in glob.glob(f"/proc/{os.getpid()}/task/*/children")
        for pid in open(f).read().split()
    ]


def test_killed_vizdoom_process_is_restarted():
    pytest.importorskip("vizdoom", reason="needs the doom extra")
    from torchrl_sosf.envs.doom import make_doom_env

    before = set(_children())
    env = RestartingEnv(lambda: make_doom_env(max_steps=100, pixels_dtype=torch.uint8, seed=0))
    td = env.reset()
    td = env.rollout(3, auto_reset=False, tensordict=td)[..., -1]["next"]
    games = [p for p in set(_children()) - before if "vizdoom" in open(f"/proc/{p}/comm").read()]
    assert len(games) == 1
    os.kill(games[0], signal.SIGKILL)  # the game process dies mid-episode
    td = env.rollout(6, auto_reset=False, tensordict=td, break_when_any_done=False)
    flags = td["next", "env_restarted"].reshape(-1)
    assert env.restarts == 1 and flags[0] and flags.sum() == 1
    assert td["pixels"].shape == (6, 12, 84, 84) and td["pixels"][-1].float().std() > 0
    new = [p for p in set(_children()) - before if "vizdoom" in open(f"/proc/{p}/comm").read()]
    assert len(new) == 1 and new[0] != games[0]
    env.close()


def test_metaworld_reset_loop_is_impossible_by_construction():
    pytest.importorskip("metaworld", reason="needs the reacher extra")
    from torchrl_sosf.envs import reacher

    # every goal of both sets is far from the parked puck: reset_model's loop exits at once
    d = np.linalg.norm(reacher.GOAL_POSITIONS[:, :2] - reacher._PUCK_PARK[None, :2], axis=-1)
    assert (d >= reacher._PUCK_GOAL_MIN_XY + 0.05).all()
    # a goal next to the puck is refused before Metaworld can loop on it
    near = reacher._PUCK_PARK.copy()
    near[0] += 0.1
    with pytest.raises(ValueError, match="loop forever"):
        reacher.make_metaworld_reach_env(goal=near)


class _InfGrad(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        return x.clone()

    @staticmethod
    def backward(ctx, grad):
        return grad * float("inf")


def _poison(monkeypatch, at: set[int], how: str = "nan"):
    forward, calls = SecondOrderSFLoss.forward, [0]

    def poisoned(self, td):
        out = forward(self, td)
        calls[0] += 1
        if calls[0] in at:
            if how == "nan":
                out["loss_psi"] = out["loss_psi"] * float("nan")
            else:
                out["loss_lambda"] = _InfGrad.apply(out["loss_lambda"])
        return out

    monkeypatch.setattr(SecondOrderSFLoss, "forward", poisoned)


def test_nonfinite_loss_stops_with_the_last_good_checkpoint_intact(tmp_path, monkeypatch):
    _poison(
        monkeypatch, {7}
    )  # 7th update: batch 4 (frames 256), after the 128/256-frame checkpoints
    with pytest.raises(NonFiniteError, match=r"loss_psi \(nan\) at update 6 \(frame 320\)"):
        run(_cfg(tmp_path))
    state = load_run_checkpoint(tmp_path)
    assert state["frames"] == 256 and state["updates"] == 6
    assert all(torch.isfinite(v).all() for v in state["model"].values())
    # and the CLI turns it into a one-paragraph error, exit status 3
    from torchrl_sosf.experiments.cli import run_from_cli

    _poison(monkeypatch, {1})
    with pytest.raises(SystemExit) as info:
        run_from_cli(_cfg(tmp_path / "cli"))
    assert info.value.code == 3


def test_nonfinite_loss_and_gradient_are_skipped_and_counted(tmp_path, monkeypatch):
    _poison(monkeypatch, {3, 4})
    run(_cfg(tmp_path / "loss", on_nonfinite="skip"))
    summary = json.loads((tmp_path / "loss" / "summary.json").read_text())
    assert summary["nonfinite_skipped"] == 2 and summary["updates"] == 2 * 9 - 2
    monkeypatch.undo()
    _poison(monkeypatch, {5}, how="grad")
    run(_cfg(tmp_path / "grad", on_nonfinite="skip"))
    summary = json.loads((tmp_path / "grad" / "summary.json").read_text())
    assert summary["nonfinite_skipped"] == 1
    state = load_run_checkpoint(tmp_path / "grad")
    assert all(torch.isfinite(v).all() for v in state["model"].values())


def test_nonfinite_gradient_names_the_loss_terms(tmp_path, monkeypatch):
    _poison(monkeypatch, {2}, how="grad")
    with pytest.raises(NonFiniteError, match=r"non-finite gradient .* of loss_psi \+ loss_lambda"):
        run(_cfg(tmp_path))


def test_nonfinite_parameter_always_stops_and_names_it(tmp_path, monkeypatch):
    make_optimizers = builders.make_optimizers

    def breaking(cfg, loss, lr):
        optims = make_optimizers(cfg, loss, lr)
        opt = next(iter(optims.values()))
        step, calls = opt.step, [0]

        def step_then_break(*args, **kwargs):
            out = step(*args, **kwargs)
            calls[0] += 1
            if calls[0] == 3:
                with torch.no_grad():
                    opt.param_groups[0]["params"][-1].view(-1)[0] = float("inf")
            return out

        opt.step = step_then_break
        return optims

    monkeypatch.setattr(builders, "make_optimizers", breaking)
    with pytest.raises(
        NonFiniteError, match=r"parameters \['[\w.]+'\] became non-finite after the step on loss_"
    ):
        run(_cfg(tmp_path, on_nonfinite="skip"))
    assert load_run_checkpoint(tmp_path)["frames"] == 128


@pytest.mark.parametrize(
    "name", ["torchrl_sosf.envs.restart", "torchrl_sosf.experiments.checkpoint"]
)
def test_docstring_examples_run(name):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.slow  # a Doom training subprocess: ~20 s on 2 shared cores
def test_doom_training_survives_its_game_process_being_killed(tmp_path):
    pytest.importorskip("vizdoom", reason="needs the doom extra")
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore", HYDRA_FULL_ERROR="0")
    proc = subprocess.Popen(
        [
            sys.executable,
            str(root / "examples" / "train_doom.py"),
            "collector.total_frames=1024",
            "collector.frames_per_batch=64",
            "collector.init_random_frames=128",
            "optim.updates_per_batch=1",
            "buffer.size=1024",
            "checkpoint_buffer=true",  # the preset's checkpoints hold no buffer; this one's do
            "eval.steps=10",
            "eval.interval_frames=0",
            "checkpoint_interval_frames=128",
            "logger.backend=none",
            "progress=false",
            f"output_dir={tmp_path}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
        ],
        cwd=root,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    def games() -> list[int]:
        pids = []
        for f in glob.glob(f"/proc/{proc.pid}/task/*/children"):
            try:  # a thread can exit between the glob and the read
                children = open(f).read().split()
            except OSError:
                continue
            for pid in children:
                try:
                    if "vizdoom" in open(f"/proc/{pid}/comm").read():
                        pids.append(int(pid))
                except OSError:
                    pass
        return pids

    killed = []
    deadline = time.monotonic() + 240
    while len(killed) < 2 and proc.poll() is None and time.monotonic() < deadline:
        metrics = tmp_path / "metrics.csv"
        rows = len(metrics.read_text().splitlines()) - 1 if metrics.is_file() else 0
        if rows >= 3 * (len(killed) + 1):  # kill the training game after 3 and 6 batches
            victims = games()
            if victims:
                os.kill(victims[0], signal.SIGKILL)
                killed.append(victims[0])
        time.sleep(0.05)
    out, err = proc.communicate(timeout=300)
    assert len(killed) == 2, err[-2000:]
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 1024 and summary["env_restarted_transitions"] >= 1
    assert "restarting it" in out + err  # logged (Hydra routes logging to stdout)
    cfg = TrainConfig()
    cfg.env.name, cfg.buffer.size = "doom", 1024
    cfg.buffer.frame_once = True  # preset=cpu's buffer
    buffer = builders.make_replay_buffer(cfg)
    state = load_run_checkpoint(tmp_path, buffer)
    assert state["frames"] == 1024
    assert len(buffer) == 1024 - summary["env_restarted_transitions"]
