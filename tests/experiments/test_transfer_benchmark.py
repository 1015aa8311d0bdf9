"""The transfer benchmark (examples/transfer_benchmark.py): its runs, table and reuse."""

from __future__ import annotations

import csv

import pytest

from torchrl_sosf.experiments.config import ConfigError
from torchrl_sosf.paper.transfer_benchmark import (
    TransferBenchmarkConfig,
    _config,
    _table,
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
        (
            "transfer_overrides",
            {"optim.learning_rate": 1e-3},
            r"transfer_overrides: 'optim.learning_rate' is not a config field",
        ),
    ],
)
def test_bad_settings_are_named(tmp_path, field, value, message):
    with pytest.raises(ConfigError, match=message):
        transfer_benchmark(_tiny(tmp_path, **{field: value}))


def test_the_dqn_control_is_axes_only(tmp_path):
    with pytest.raises(ConfigError, match="dqn_control=true runs benchmarks/axes_dqn_control.py"):
        transfer_benchmark(_tiny(tmp_path, environment="reacher", dqn_control=True))


def test_transfer_overrides_set_the_transfer_runs_only(tmp_path):
    tc = _tiny(
        tmp_path,  # dotted keys (YAML) and nested ones (the command line's form) alike
        transfer_overrides={"exploration.eps_init": 0.2, "optim": {"updates_per_batch": 8}},
        scratch_overrides={"hard": {"optim.updates_per_batch": 4}},
    )
    runs = {
        arm: _config(tc, "hard", "second_order", 0, arm, tmp_path)
        for arm in ("train", "reward", "sf", "finetune", "scratch")
    }
    epsilon = {arm: cfg.exploration.eps_init for arm, cfg in runs.items()}
    updates = {arm: cfg.optim.updates_per_batch for arm, cfg in runs.items()}
    # the source and the from-scratch control explore from 1, as a new agent must
    assert epsilon == {"train": 1.0, "reward": 0.2, "sf": 0.2, "finetune": 0.2, "scratch": 1.0}
    assert updates == {"train": 2, "reward": 8, "sf": 8, "finetune": 8, "scratch": 4}
    assert all(runs[arm].transfer.mode == arm for arm in ("reward", "sf", "finetune"))
    tc.scratch_overrides["easy"] = {"model.num_policies": 8}  # a variant this run skips
    header = _table(tc, [], 0.0)[2]
    assert "Transfer runs' own settings: `exploration.eps_init=0.2`, " in header
    assert (
        "`optim.updates_per_batch=8`. From scratch on hard: `optim.updates_per_batch=4`." in header
    )
    assert "easy" not in header


def test_every_preset_composes_and_reacher_utd4_compares_equal_updates_per_frame(tmp_path):
    """The presets of examples/transfer_benchmark.py validate; preset=reacher_utd4 reuses
    preset=reacher's source runs and gives its transfer runs and its from-scratch control
    the same updates per frame."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from torchrl_sosf.paper.transfer_benchmark import _validate

    ConfigStore.instance().store(name="transfer_benchmark_schema", node=TransferBenchmarkConfig)
    configs = Path(__file__).parents[2] / "examples" / "paper_configs" / "transfer_benchmark"
    presets = sorted(p.stem for p in (configs / "preset").glob("*.yaml"))
    assert {"axes_fast", "reacher", "reacher_utd4"} <= set(presets)
    composed = {}
    with initialize_config_dir(str(configs), version_base="1.3"):
        for preset in presets:
            tc = OmegaConf.to_object(compose("config", overrides=[f"preset={preset}"]))
            _validate(tc)
            assert tc.output_dir.startswith("runs/"), (preset, tc.output_dir)
            composed[preset] = tc
    base, fast = composed["reacher"], composed["reacher_utd4"]
    source = ("train_frames", "train_annealing_frames", "loss", "overrides", "variant_overrides")
    assert all(getattr(base, k) == getattr(fast, k) for k in source)
    for variant in ("easy", "hard"):
        runs = {
            arm: _config(fast, variant, "second_order", 0, arm, tmp_path)
            for arm in ("train", "finetune", "scratch")
        }
        assert runs["train"] == _config(base, variant, "second_order", 0, "train", tmp_path)
        assert runs["finetune"].optim.updates_per_batch == 4 * runs["train"].optim.updates_per_batch
        assert runs["scratch"].optim.updates_per_batch == runs["finetune"].optim.updates_per_batch
        assert runs["finetune"].exploration.eps_init == 0.2
        assert runs["scratch"].exploration.eps_init == 1.0
