"""The transfer benchmark (examples/transfer_benchmark.py): its runs, table and reuse."""

from __future__ import annotations

import csv

import pytest

from torchrl_sosf.experiments.config import ConfigError
from torchrl_sosf.paper.transfer_benchmark import (
    TransferBenchmarkConfig,
    eval_curve,
    transfer_benchmark,
)


def _tiny(out, **kwargs) -> TransferBenchmarkConfig:
    tc = TransferBenchmarkConfig(
        output_dir=str(out),
        seeds=[0],
        variants=["hard"],
        models=["second_order"],
        workers=1,
        dqn_control=False,
        train_frames=2048,
        train_annealing_frames=1024,
        transfer_frames=1024,
        scratch_frames=1024,
        annealing_frames=512,
        eval_interval=512,
        init_random_frames=256,
        overrides={
            "env.observation": "paper",
            "collector.init_random_frames": 256,
            "collector.frames_per_batch": 256,
            "env.num_envs": 16,
            "optim.updates_per_batch": 2,
            "eval.num_envs": 4,
            "eval.steps": 30,
        },
    )
    for k, v in kwargs.items():
        setattr(tc, k, v)
    return tc


def test_the_benchmark_runs_every_arm_and_reuses_finished_runs(tmp_path):
    table = transfer_benchmark(_tiny(tmp_path))
    with open(tmp_path / "cells.csv") as f:
        cells = list(csv.DictReader(f))
    assert sorted(c["arm"] for c in cells) == ["finetune", "reward", "scratch", "sf", "source"]
    zero_shot = next(c for c in cells if c["arm"] == "source")  # the source, 0 frames
    assert zero_shot["frames"] == "0" and zero_shot["run_dir"].endswith("seed0_train")
    for c in cells:  # every arm evaluated at 512 and 1024 frames on the test goals
        if c["arm"] == "source":
            continue
        curve = eval_curve(tmp_path / "runs" / c["run_dir"].split("/runs/")[-1])
        assert [f for f, _, _ in curve] == [512, 1024]
        assert 0 <= float(c["final_goal_reached"]) <= 1
    text = table.read_text()
    assert "transfer, mode=sf (o, A, psi, Lambda)" in text and "from scratch" in text
    assert (tmp_path / "curves_hard.png").stat().st_size > 0
    source = tmp_path / "runs" / "hard_second_order_seed0_train" / "checkpoint.pt"
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*/checkpoint.pt")}
    assert source in stamps and len(stamps) == 5
    transfer_benchmark(_tiny(tmp_path))  # runs=reuse: nothing is trained again
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_a_multitask_source_transfers_with_every_mode(tmp_path):
    tc = _tiny(
        tmp_path,
        variants=["easy"],
        scratch=False,
        variant_overrides={"easy": {"model.num_policies": 4}},
    )
    transfer_benchmark(tc)
    with open(tmp_path / "cells.csv") as f:
        cells = {c["arm"]: c for c in csv.DictReader(f)}
    assert sorted(cells) == ["finetune", "reward", "sf"]
    assert all(c["frames"] == "1024" for c in cells.values())


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("modes", ["psi"], r"modes must be a non-empty list of \('reward', 'sf', 'finetune'\)"),
        ("environment", "doom", r"environment must be one of \('axes', 'reacher'\)"),
        ("threshold", 1.5, r"threshold must be a goal-reached rate in \(0, 1\]"),
        ("runs", "again", r"runs must be one of \('train', 'reuse'\)"),
    ],
)
def test_bad_settings_are_named(tmp_path, field, value, message):
    with pytest.raises(ConfigError, match=message):
        transfer_benchmark(_tiny(tmp_path, **{field: value}))


def test_the_dqn_control_is_axes_only(tmp_path):
    with pytest.raises(ConfigError, match="dqn_control=true runs benchmarks/axes_dqn_control.py"):
        transfer_benchmark(_tiny(tmp_path, environment="reacher", dqn_control=True))
