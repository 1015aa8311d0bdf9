"""The TorchRL logger backends selectable from the config write the logged metrics.

Each backend runs a tiny training through `run(cfg)` and the test reads back what the
backend wrote. TensorBoard and W&B (offline) need the `loggers` extra: skipped cleanly
where it is missing; CI installs it.
"""

from __future__ import annotations

import csv
import importlib.util
import time

import pytest

from torchrl_sosf.experiments import TrainConfig, run

# what loop.py logs per collected batch once learning has started
EXPECTED = {
    "train/loss_psi",
    "train/loss_lambda",
    "train/loss_reward",
    "train/loss_reconstruction",
    "train/td_error_psi",
    "train/td_error_lambda",
    "train/lambda_trace",
    "train/reward_error",
    "train/psi_norm",
    "train/epsilon",
    "train/fps",
    "train/reward_per_step",
}


def _tiny(tmp_path, backend: str) -> TrainConfig:
    cfg = TrainConfig()
    cfg.env.num_envs = 16
    cfg.collector.total_frames = 3 * 256
    cfg.collector.frames_per_batch = 256
    cfg.collector.init_random_frames = 256
    cfg.optim.updates_per_batch = 2
    cfg.optim.batch_size = 32
    cfg.eval.interval_frames = 0
    cfg.eval.num_envs, cfg.eval.steps = 4, 5
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(tmp_path), False, backend
    return cfg


def test_csv_logger_writes_every_metric(tmp_path):
    run(_tiny(tmp_path, "csv"))
    # torchrl's CSVLogger writes one file per scalar, named after it ("/" kept as folders)
    files = {
        str(p.relative_to(p.parents[1]).with_suffix("")): p
        for p in (tmp_path / "logs").rglob("*.csv")
    }
    names = set(files)
    for key in EXPECTED:
        assert key in names, f"{key} not in CSV logs {sorted(names)}"
    # values: the metrics.csv row and the logger agree
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    loss_log = files["train/loss_psi"].read_text().split()
    logged = [float(line.split(",")[1]) for line in loss_log]
    assert logged == pytest.approx([float(r["train/loss_psi"]) for r in rows], rel=1e-6)


@pytest.mark.skipif(
    importlib.util.find_spec("tensorboard") is None, reason="extra `loggers` missing"
)
def test_tensorboard_logger_writes_event_files(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run(_tiny(tmp_path, "tensorboard"))
    (event_file,) = list((tmp_path / "logs").rglob("events.out.tfevents.*"))
    acc = EventAccumulator(str(event_file.parent))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert EXPECTED <= tags, sorted(EXPECTED - tags)
    steps = [e.step for e in acc.Scalars("train/loss_psi")]
    assert steps == [256, 512, 768]  # one point per collected batch, at its frame count


@pytest.mark.skipif(importlib.util.find_spec("wandb") is None, reason="extra `loggers` missing")
def test_wandb_offline_logger_writes_a_local_run(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))  # no ~/.config or ./wandb writes
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "wandb_config"))
    monkeypatch.setenv("WANDB_CACHE_DIR", str(tmp_path / "wandb_cache"))
    import wandb

    run(_tiny(tmp_path, "wandb"))
    assert wandb.run is not None and wandb.run.settings.mode in ("offline", "dryrun")
    assert wandb.run.project == "torchrl-sosf"  # cfg.logger.project reaches wandb.init
    wandb.finish()  # the loop leaves the run open (as torchrl's WandbLogger does); flush it
    runs = list((tmp_path / "logs").rglob("offline-run-*"))
    assert len(runs) == 1, runs
    (data,) = list(runs[0].glob("*.wandb"))
    # the offline run file holds the logged keys. wandb-core writes it from its own
    # process and finish() can return before the last block reaches disk (a loaded CI
    # machine saw only the 7-byte header), so wait for the writer, within a deadline
    keys = ("train/loss_psi", "train/lambda_trace", "train/epsilon")
    deadline = time.monotonic() + 60.0
    while True:
        blob = data.read_bytes()
        missing = [key for key in keys if key.encode() not in blob]
        if not missing or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert not missing, f"{missing} not in {data} ({len(blob)} bytes after 60 s)"
