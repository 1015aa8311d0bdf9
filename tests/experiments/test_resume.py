"""Checkpoint / resume: a run killed with SIGKILL, or stopped by SIGINT, and resumed equals an
uninterrupted one."""

from __future__ import annotations

import csv
import io
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tiny_runs import die_at_batch, set_fields, signal_at_batch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_sosf.experiments.checkpoint import load_run_checkpoint, save_run_checkpoint
from torchrl_sosf.experiments.config import ConfigError, TrainConfig
from torchrl_sosf.experiments.guards import RunInterrupted
from torchrl_sosf.experiments.loop import run

ROOT = Path(__file__).resolve().parents[2]
# 24 batches of 128 frames, a checkpoint after every batch; learning from batch 4
SMALL = [
    "env.num_envs=16",
    "collector.frames_per_batch=128",
    "collector.total_frames=3072",
    "collector.init_random_frames=512",
    "optim.updates_per_batch=4",
    "optim.batch_size=64",
    "exploration.annealing_frames=2048",
    "buffer.size=2000",
    "eval.interval_frames=640",
    "eval.num_envs=8",
    "eval.steps=10",
    "checkpoint_interval_frames=128",
    "metric_window=300",
    "logger.backend=none",
    "progress=false",
    "seed=3",
]
BATCHES = 24


def _start(out: Path, *extra: str) -> subprocess.Popen:
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        HYDRA_FULL_ERROR="0",
        PYTHONWARNINGS="ignore",
        PYTHONPATH=str(ROOT),
    )
    return subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "examples" / "train.py"),
            *SMALL,
            f"output_dir={out}",
            f"hydra.run.dir={out / 'hydra'}",
            *extra,
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        text = f.read()
    # polled while the run writes: a line without its newline is still being written
    rows = list(csv.DictReader(io.StringIO(text[: text.rfind("\n") + 1])))
    for r in rows:
        r.pop("train/fps")  # wall-clock: the one column that cannot match
    return rows


@pytest.mark.slow  # five training processes: about a minute on 2 shared cores
def test_sigkill_and_resume_matches_uninterrupted_run(tmp_path):
    rng = random.Random(1234)
    ref_dir, run_dir = tmp_path / "reference", tmp_path / "killed"
    reference = _start(ref_dir)

    kills = 0
    proc = _start(run_dir)  # a new run; each restart resumes it
    for _ in range(3):
        # kill when a random number of batches is logged, after a random extra delay,
        # so that the kill may land in a batch, in the evaluation or in a checkpoint write
        target = len(_rows(run_dir / "metrics.csv")) + rng.randint(2, 5)
        deadline = time.monotonic() + 120
        while len(_rows(run_dir / "metrics.csv")) < target and proc.poll() is None:
            assert time.monotonic() < deadline, "the training subprocess made no progress"
            time.sleep(0.005)
        time.sleep(rng.uniform(0.0, 0.05))
        if proc.poll() is not None:
            break  # finished before the kill
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        kills += 1
        # the checkpoint left behind is complete and loadable, whatever the kill interrupted
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(2000))
        state = load_run_checkpoint(run_dir, buffer)
        assert state is not None and len(buffer) == min(state["frames"], 2000)
        proc = _start(run_dir, "resume=true")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err[-3000:]
    assert kills == 3

    ref, got = _rows(ref_dir / "metrics.csv"), _rows(run_dir / "metrics.csv")
    assert len(ref) == BATCHES and [int(r["frames"]) for r in got] == [
        128 * (i + 1) for i in range(BATCHES)
    ]
    assert got == ref  # every logged value, as text: bit for bit
    a = torch.load(ref_dir / "checkpoint.pt", weights_only=False)
    b = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    for part in ("model", "loss"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), (part, k)
    assert a["updates"] == b["updates"] == 4 * (BATCHES - 3)
    # only the buffer of the final checkpoint is left on disk
    assert len([p for p in run_dir.iterdir() if "replay_buffer" in p.name]) == 1


@pytest.mark.slow  # three training processes: about 30 s on 2 shared cores
def test_sigint_and_the_printed_resume_command_match_uninterrupted_run(tmp_path):
    """The Ctrl-C of the README: SIGINT, exit status 130, then the command it prints."""
    import re
    import shlex

    ref_dir, run_dir = tmp_path / "reference", tmp_path / "stopped"
    reference = _start(ref_dir)
    # no periodic checkpoint: the one the signal writes is the one resumed
    proc = _start(run_dir, "checkpoint_interval_frames=1000000")
    target = random.Random(34).randint(6, 14)  # seeded: Ctrl-C after this many rows
    deadline = time.monotonic() + 120
    while len(_rows(run_dir / "metrics.csv")) < target:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the training subprocess made no progress"
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    stopped = len(_rows(run_dir / "metrics.csv"))
    assert target <= stopped < BATCHES
    (command,) = re.findall(r"resume with: (.*)", err)
    args = shlex.split(command)
    assert args[0] == "python"
    resumed = subprocess.run(
        [sys.executable, *args[1:]],
        cwd=ROOT,
        env=dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore", PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err[-3000:]
    assert _rows(run_dir / "metrics.csv") == _rows(ref_dir / "metrics.csv")  # bit for bit
    a = torch.load(ref_dir / "checkpoint.pt", weights_only=False)
    b = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    for part in ("model", "loss", "optimizers"):
        _same_tensors(a[part], b[part], part)


def _cfg(out: Path, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = 768, 256
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    cfg.checkpoint_interval_frames = 256
    set_fields(cfg, overrides)
    return cfg


def test_crash_and_resume_in_process_matches_uninterrupted_run(tmp_path, monkeypatch):
    """The fast version of the SIGKILL test: the run dies inside a batch, twice."""
    from torchrl_sosf.experiments import builders

    overrides = {
        "collector.total_frames": 1536,
        "checkpoint_interval_frames": 384,
        "eval.interval_frames": 512,
    }
    ref = run(_cfg(tmp_path / "ref", **overrides))
    make_buffer = builders.make_replay_buffer
    for k in (5, 4):  # dies at frame 640 (checkpoint: 384), then 1152 (checkpoint: 768)
        die_at_batch(monkeypatch, k)  # after collecting batch k, before its updates
        with pytest.raises(KeyboardInterrupt):
            run(_cfg(tmp_path / "run", resume=k != 5, **overrides))  # new, then resumed
        with open(tmp_path / "run" / "metrics.csv", "a") as f:
            f.write("1")  # a row cut short by the kill ("1" of "1280,...")
    monkeypatch.setattr(builders, "make_replay_buffer", make_buffer)
    got = run(_cfg(tmp_path / "run", resume=True, **overrides))
    assert _rows(tmp_path / "run" / "metrics.csv") == _rows(tmp_path / "ref" / "metrics.csv")
    assert got.score == ref.score and got.eval_score == ref.eval_score
    a = torch.load(ref.checkpoint, weights_only=False)
    b = torch.load(got.checkpoint, weights_only=False)
    assert all(torch.equal(a["loss"][k], b["loss"][k]) for k in a["loss"])
    assert a["resume"]["window"] == b["resume"]["window"]


def _same_tensors(a: dict, b: dict, where: str = "") -> None:
    assert a.keys() == b.keys(), where
    for k in a:
        if isinstance(a[k], dict):
            _same_tensors(a[k], b[k], f"{where}.{k}")
        elif isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), f"{where}.{k}"


def test_sigint_and_resume_in_process_matches_uninterrupted_run(tmp_path, monkeypatch):
    """Ctrl-C twice (at seeded batches off the checkpoint schedule), each time resumed:
    the rows and the final tensors are the uninterrupted run's."""
    from torchrl_sosf.experiments import builders

    overrides = {
        "collector.total_frames": 1536,
        "checkpoint_interval_frames": 384,
        "eval.interval_frames": 512,
    }
    ref = run(_cfg(tmp_path / "ref", **overrides))
    make_buffer = builders.make_replay_buffer
    # seeded: the same batches every time, none on the 384-frame checkpoint schedule
    # (there the periodic checkpoint is the final one)
    first, second = random.Random(34).choice([(4, 3), (5, 2), (5, 3)])
    frames = []
    for k in (first, second):
        signal_at_batch(monkeypatch, k, signal.SIGINT)
        with pytest.raises(RunInterrupted) as stop:
            run(_cfg(tmp_path / "run", resume=bool(frames), **overrides))  # new, then resumed
        frames.append(stop.value.frames)
        state = torch.load(stop.value.checkpoint, weights_only=False)
        assert state["frames"] == frames[-1] and frames[-1] % 384 != 0
        # the final checkpoint holds the episodes in progress, as a periodic one does
        assert state["collector"]["carrier"] is not None
    assert frames == [128 * first, 128 * (first + second)]
    monkeypatch.setattr(builders, "make_replay_buffer", make_buffer)
    got = run(_cfg(tmp_path / "run", resume=True, **overrides))
    assert _rows(tmp_path / "run" / "metrics.csv") == _rows(tmp_path / "ref" / "metrics.csv")
    assert got.score == ref.score and got.eval_score == ref.eval_score
    a = torch.load(ref.checkpoint, weights_only=False)
    b = torch.load(got.checkpoint, weights_only=False)
    for part in ("model", "loss", "optimizers", "exploration"):
        _same_tensors(a[part], b[part], part)
    assert a["resume"]["window"] == b["resume"]["window"] and a["updates"] == b["updates"]


def test_resume_refuses_a_changed_config(tmp_path):
    run(_cfg(tmp_path, **{"collector.total_frames": 256}))
    with pytest.raises(ConfigError, match=r"resume: optim\.lr is 0\.5 .* optim\.lr=0\.001"):
        run(_cfg(tmp_path, resume=True, **{"optim.lr": 0.5}))


def test_resume_without_checkpoint_is_an_error_and_finished_run_is_a_no_op(tmp_path):
    with pytest.raises(ConfigError, match="resume: no checkpoint in .*: nothing to resume"):
        run(_cfg(tmp_path, resume=True))
    first = run(_cfg(tmp_path))
    rows = _rows(tmp_path / "metrics.csv")
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    again = run(_cfg(tmp_path, resume=True))
    assert again.score == first.score and _rows(tmp_path / "metrics.csv") == rows
    after = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert after["frames"] == state["frames"] == 768
    assert all(torch.equal(state["model"][k], after["model"][k]) for k in state["model"])


def test_checkpoint_buffer_false_leaves_the_buffer_out_and_a_resume_refills_it(tmp_path, capsys):
    """checkpoint_buffer=false: no buffer dump; the resume says it refills the buffer and
    updates again at frame 512 + init_random_frames (256) = 768; switching it back on at the
    resume puts the buffer in the next checkpoint. The default keeps the buffer."""
    full = run(_cfg(tmp_path / "full", **{"collector.total_frames": 512}))
    assert len(list(full.output_dir.glob("replay_buffer-*"))) == 1
    out = tmp_path / "run"
    run(_cfg(out, checkpoint_buffer=False, **{"collector.total_frames": 512}))
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["replay_buffer_dir"] is None and not list(out.glob("replay_buffer-*"))
    assert state["updates"] == 6  # 2 per batch at 256, 384, 512
    capsys.readouterr()
    resumed = run(_cfg(out, resume=True, checkpoint_buffer=True))
    said = capsys.readouterr().out
    assert "the checkpoint holds no replay buffer (written with checkpoint_buffer=false)" in said
    assert "updates resume at frame 768" in said
    updates = {int(r["frames"]): int(r["updates"]) for r in _rows(out / "metrics.csv")}
    assert updates[640] == 6 and updates[768] == 8  # none while it refills
    assert json.loads((resumed.output_dir / "summary.json").read_text())["updates"] == 8
    assert len(list(out.glob("replay_buffer-*"))) == 1  # checkpoint_buffer=true from here on


def test_checkpoint_pair_survives_a_failed_write(tmp_path, monkeypatch):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
    save_run_checkpoint(tmp_path, {"frames": 4}, rb)
    rb.extend(TensorDict({"x": torch.arange(4.0, 6.0)}, [2]))

    def die(*args, **kwargs):  # the process "dies" after the buffer, before the state file
        raise KeyboardInterrupt

    import torchrl_sosf.experiments.checkpoint as ckpt

    monkeypatch.setattr(ckpt, "save_checkpoint", die)
    with pytest.raises(KeyboardInterrupt):
        save_run_checkpoint(tmp_path, {"frames": 6}, rb)
    monkeypatch.undo()
    restored = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    assert load_run_checkpoint(tmp_path, restored)["frames"] == 4
    assert len(restored) == 4 and torch.equal(restored.storage[:4]["x"], torch.arange(4.0))
