"""Run folders: no command modifies another run, resume works with the README's defaults,
Ctrl-C / SIGTERM leave a checkpoint, checkpoints are small and check the free disk space,
and failed invocations leave no folders behind."""

from __future__ import annotations

import csv
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tiny_runs import set_fields
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_sosf.experiments import checkpoint as ckpt
from torchrl_sosf.experiments.checkpoint import (
    DiskSpaceError,
    load_run_checkpoint,
    save_run_checkpoint,
)
from torchrl_sosf.experiments.config import ConfigError, TrainConfig
from torchrl_sosf.experiments.loop import run

ROOT = Path(__file__).resolve().parents[2]
# batches of 128 frames; a long run, so that a signal lands in the middle of it
LONG = [
    "env.num_envs=16",
    "collector.frames_per_batch=128",
    "collector.total_frames=10000000",
    "collector.init_random_frames=256",
    "optim.updates_per_batch=2",
    "optim.batch_size=32",
    "buffer.size=20000",
    "eval.interval_frames=0",
    "eval.num_envs=4",
    "eval.steps=5",
    "metric_window=300",
    "logger.backend=none",
    "progress=false",
    "seed=5",
]


def _cfg(out: Path | None, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir = None if out is None else str(out)
    cfg.progress, cfg.logger.backend = False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = 512, 256
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    set_fields(cfg, overrides)
    return cfg


def _frames(path: Path) -> list[int]:
    with open(path, newline="") as f:
        return [int(r["frames"]) for r in csv.DictReader(f)]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


# -- data safety -------------------------------------------------------------------------
def test_a_new_run_refuses_a_folder_that_holds_another_run(tmp_path):
    run(_cfg(tmp_path))
    before = _snapshot(tmp_path)
    with pytest.raises(ConfigError) as err:
        run(_cfg(tmp_path, seed=1))
    message = str(err.value)
    assert str(tmp_path) in message and "resume=true" in message and "output_dir" in message
    assert "\n" not in message
    assert _snapshot(tmp_path) == before  # not one byte of the earlier run changed


def test_transfer_never_overwrites_the_trained_checkpoint(tmp_path):
    trained = run(_cfg(tmp_path))
    before = _snapshot(tmp_path)
    cfg = _cfg(tmp_path, mode="transfer")
    cfg.transfer.checkpoint = str(trained.checkpoint)
    with pytest.raises(ConfigError, match="holds another run"):
        run(cfg)
    cfg = _cfg(tmp_path, mode="transfer", resume=True)
    cfg.transfer.checkpoint = str(trained.checkpoint)
    with pytest.raises(ConfigError, match="resume: mode is 'transfer'"):
        run(cfg)
    assert _snapshot(tmp_path) == before


def test_resume_with_nothing_to_resume_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match=r"resume: no checkpoint in .*nothing to resume"):
        run(_cfg(tmp_path / "mistyped", resume=True))
    assert not (tmp_path / "mistyped").exists()  # and no folder was made for it


def test_resume_picks_the_latest_run_of_the_same_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # default folders: runs/<time>_...
    first = run(_cfg(None, seed=1))
    other = run(_cfg(None, seed=2))  # a later run of another config
    assert first.output_dir.parent == other.output_dir.parent == Path("runs")
    longer = run(_cfg(None, seed=1, resume=True, **{"collector.total_frames": 768}))
    assert longer.output_dir == first.output_dir and longer.frames == 768
    assert _frames(first.output_dir / "metrics.csv") == [128 * (i + 1) for i in range(6)]
    with pytest.raises(ConfigError, match="resume: no run of this config under runs"):
        run(_cfg(None, seed=3, resume=True))


def test_a_run_that_never_started_leaves_no_folder(tmp_path, monkeypatch):
    from torchrl_sosf.experiments import builders

    def broken(*args, **kwargs):
        raise RuntimeError("simulator missing")

    monkeypatch.setattr(builders, "make_collector", broken)
    with pytest.raises(RuntimeError, match="simulator missing"):
        run(_cfg(tmp_path / "new"))
    assert not (tmp_path / "new").exists()


# -- disk ----------------------------------------------------------------------------------
def test_checkpoint_of_a_small_run_stores_only_the_filled_buffer(tmp_path):
    # the default 100k-transition buffer holds 512 transitions: 86 MB were written before
    result = run(_cfg(tmp_path))
    size = sum(p.stat().st_size for p in tmp_path.rglob("*") if p.is_file())
    assert size < 3_000_000, size
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))
    assert load_run_checkpoint(tmp_path, buffer)["frames"] == result.frames == 512
    assert len(buffer) == 512 and buffer.storage.max_size == 100_000


def test_partial_buffer_round_trips_and_keeps_filling(tmp_path):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
    save_run_checkpoint(tmp_path, {"frames": 4}, rb)
    restored = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    load_run_checkpoint(tmp_path, restored)
    assert len(restored) == 4 and torch.equal(restored.storage[:4]["x"], torch.arange(4.0))
    restored.extend(TensorDict({"x": torch.arange(4.0, 12.0)}, [8]))  # wraps round
    rb.extend(TensorDict({"x": torch.arange(4.0, 12.0)}, [8]))
    assert len(restored) == 10 and torch.equal(restored.storage[:]["x"], rb.storage[:]["x"])


def test_checkpoint_checks_free_space_and_keeps_the_previous_one(tmp_path, monkeypatch):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    rb.extend(TensorDict({"x": torch.zeros(100, 256)}, [100]))
    save_run_checkpoint(tmp_path, {"frames": 100}, rb)
    rb.extend(TensorDict({"x": torch.ones(100, 256)}, [100]))
    usage = ckpt.shutil.disk_usage(tmp_path)
    monkeypatch.setattr(
        ckpt.shutil, "disk_usage", lambda path: usage._replace(free=50_000)
    )  # less than the new buffer's 200 x 256 floats
    with pytest.raises(DiskSpaceError, match=r"not enough free disk space .* MB free"):
        save_run_checkpoint(tmp_path, {"frames": 200}, rb)
    monkeypatch.undo()
    restored = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    assert load_run_checkpoint(tmp_path, restored)["frames"] == 100 and len(restored) == 100
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# -- signals, with real processes ----------------------------------------------------------
def _start(*args: str, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore", PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, str(ROOT / "examples" / "train.py"), *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_rows(metrics: Path, proc: subprocess.Popen, rows: int) -> None:
    deadline = time.monotonic() + 240
    while not (metrics.is_file() and len(metrics.read_text().splitlines()) > rows):
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the training subprocess made no progress"
        time.sleep(0.05)


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_writes_a_checkpoint_and_says_how_to_resume(tmp_path, sig, status):
    proc = _start(*LONG, cwd=tmp_path)  # the README's defaults: runs/<time>_... under cwd
    (folder,) = _wait_for_folder(tmp_path / "runs", proc)
    _wait_for_rows(folder / "metrics.csv", proc, 3)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err[-3000:]
    assert "Traceback" not in err, err
    frames = _frames(folder / "metrics.csv")
    state = torch.load(folder / "checkpoint.pt", weights_only=False)
    assert state["frames"] == frames[-1]  # the final checkpoint covers every logged row
    # one line names the checkpoint and the exact command that resumes it
    (command,) = re.findall(r"resume with: (.*)", err)
    assert str(Path("runs") / folder.name / "checkpoint.pt") in err
    args = shlex.split(command)
    assert args[0] == "python" and "resume=true" in args
    assert f"output_dir={Path('runs') / folder.name}" in args
    log = (folder / "train.log").read_text()
    assert "train second_order" in log and "interrupted" in log  # train.log is the run's log

    # resume=true with the README's defaults continues the latest run of this config
    more = [a for a in LONG if not a.startswith("collector.total_frames")]
    total = frames[-1] + 256
    proc = _start(*more, f"collector.total_frames={total}", "resume=true", cwd=tmp_path)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    assert f"results written to {Path('runs') / folder.name}" in out
    assert _frames(folder / "metrics.csv") == list(range(128, total + 1, 128))  # no gap
    assert [p.name for p in (tmp_path / "runs").iterdir()] == [folder.name]  # no empty folders


def test_sigkill_leaves_no_empty_hydra_folder_beside_the_output_dir(tmp_path):
    out = tmp_path / "mine"
    proc = _start(*LONG, f"output_dir={out}", cwd=tmp_path)  # Hydra's folder: runs/<time>_...
    _wait_for_rows(out / "metrics.csv", proc, 2)
    proc.kill()  # SIGKILL: no finally, no atexit
    proc.communicate(timeout=60)
    runs = tmp_path / "runs"
    assert not runs.exists() or not list(runs.iterdir()), list(runs.iterdir())
    assert (out / "checkpoint.pt").is_file() or (out / "metrics.csv").is_file()


def _wait_for_folder(runs: Path, proc: subprocess.Popen) -> list[Path]:
    deadline = time.monotonic() + 240
    while not (runs.is_dir() and any((p / "metrics.csv").is_file() for p in runs.iterdir())):
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the training subprocess made no progress"
        time.sleep(0.05)
    return list(runs.iterdir())


def test_failed_invocations_leave_no_run_folders(tmp_path):
    proc = _start("optim.lr=-1", cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "error: optim.lr must be" in err, err
    proc = _start("+foo=1", cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "error: unknown key 'foo'" in err, err
    runs = tmp_path / "runs"
    assert not runs.exists() or not list(runs.iterdir()), list(runs.iterdir())


def test_torchrl_log_lines_go_above_the_bar_without_colour_and_into_train_log(tmp_path, capsys):
    import logging

    from torchrl_sosf.experiments.guards import RunLog

    torchrl = logging.getLogger("torchrl")
    level = torchrl.level
    torchrl.setLevel(logging.INFO)  # other tests quiet it
    with RunLog(tmp_path, progress=True):
        torchrl.info("Initialized LazyTensorStorage")
    torchrl.info("after the run")  # torchrl's own handler again
    torchrl.setLevel(level)
    out = capsys.readouterr().out
    assert "[torchrl] Initialized LazyTensorStorage\n" in out
    assert "\033[" not in out.split("after the run")[0]  # no raw colour codes in the bar
    log = (tmp_path / "train.log").read_text()
    assert "Initialized LazyTensorStorage" in log and "after the run" not in log
