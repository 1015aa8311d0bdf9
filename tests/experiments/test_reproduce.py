"""The reproduction pipeline (fast preset): every output exists and is well-formed.

This checks the pipeline, not the paper's numbers (those are in docs/results/axes).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _reproduce(*overrides: str, timeout: int = 900) -> subprocess.CompletedProcess:
    """``examples/reproduce.py`` with Hydra ``overrides``, in a subprocess (no progress bars)."""
    return subprocess.run(
        [sys.executable, str(ROOT / "examples" / "reproduce.py"), *overrides, "progress=false"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        env=dict(os.environ, PYTHONWARNINGS="ignore", MUJOCO_GL="egl"),
    )


@pytest.fixture(scope="module")
def fast_reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = _reproduce("preset=fast", f"output_dir={out}", "workers=2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_table_has_every_cell_beside_the_paper(fast_reproduction):
    out, proc = fast_reproduction
    table = (out / "results.md").read_text()
    assert table in proc.stdout
    scores = table.split("Goal-reached rate, training")[0]  # the first table
    rows = {
        line.split("|")[1].strip(): line for line in scores.splitlines() if line.startswith("| ")
    }
    for model, paper in [
        ("Random", "(-3.43)"),
        ("Linear SF", "(-1.58)"),
        ("Second-Order SF", "(-1.31)"),
    ]:
        assert model in rows
        cells = [c.strip() for c in rows[model].split("|")[2:-1]]
        assert len(cells) == 4 and all("+-" in c for c in cells), rows[model]
        # the goal-reached rate beside every score
        assert all(", goal " in c and c.endswith("%") for c in cells), rows[model]
    assert "(-1.58)" in rows["Linear SF"] and "(-1.31)" in rows["Second-Order SF"]
    assert "Parameters" in table and "2,100" in table
    for title in (
        "Goal-reached rate, greedy evaluation",
        "Return per episode, training",
        "Return per episode, greedy evaluation",
        "abs(Q) at the 9 start cells",
    ):
        assert title in table


def test_curves_and_raw_metrics(fast_reproduction):
    out, _ = fast_reproduction
    for variant in ("easy", "hard"):
        for phase in ("train", "transfer"):
            png = out / f"curves_{variant}_{phase}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(out / "curves.csv") as f:
        rows = list(csv.DictReader(f))
    keys = {(r["variant"], r["model"], r["phase"], r["seed"]) for r in rows}
    assert len(keys) == 2 * 3 * 2 * 2  # variants x models (incl. random) x phases x seeds
    assert all(-30 < float(r["reward_per_step_last1000"]) <= 0 for r in rows)
    with open(out / "cells.csv") as f:
        cells = list(csv.DictReader(f))
    assert len(cells) == 24
    for cell in cells:
        assert 0 <= float(cell["goal_reached"]) <= 1 and 0 <= float(cell["eval_goal_reached"]) <= 1
        assert -25 * 30 < float(cell["episode_return"]) <= 0
        if cell["model"] != "random":
            run_dir = Path(cell["run_dir"])
            assert (run_dir / "config.yaml").is_file() and (run_dir / "summary.json").is_file()
            assert int(cell["num_parameters"]) > 0
            assert float(cell["start_abs_q"]) >= 0  # measured for every trained cell
            # the preset's paper observation: easy R^8, in every run's config
            config = (run_dir / "config.yaml").read_text()
            assert "observation: paper" in config and "arena_scale: 2.0" in config
            # easy: the task-id model (variant_overrides); hard: one head, as the paper's R^4
            # names the goal
            heads = "num_policies: 4" if cell["variant"] == "easy" else "num_policies: null"
            assert heads in config, (cell["variant"], cell["phase"])
    assert (out / "reproduce_config.json").is_file()


def test_collect_reads_back_the_finished_chains(fast_reproduction, tmp_path):
    """``runs=collect``: the finished chains' rows, identical to the run's own; an
    unfinished chain is left out and named."""
    import shutil

    out, _ = fast_reproduction
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    with open(out / "cells.csv") as f:
        original = {(r["variant"], r["model"], r["phase"], r["seed"]): r for r in csv.DictReader(f)}
    shutil.rmtree(copy / "runs" / "hard_second_order_seed1_transfer")  # an unfinished chain
    proc = _reproduce("preset=fast", f"output_dir={copy}", "workers=1", "runs=collect")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[torchrl-sosf] train" not in proc.stdout + proc.stderr  # nothing was re-run
    with open(copy / "cells.csv") as f:
        collected = list(csv.DictReader(f))
    assert len(collected) == 22  # the two rows of the unfinished chain are left out
    for row in collected:
        key = (row["variant"], row["model"], row["phase"], row["seed"])
        assert key[:2] != ("hard", "second_order") or key[3] != "1"
        mine = {k: v for k, v in row.items() if k != "run_dir"}
        assert mine == {k: v for k, v in original[key].items() if k != "run_dir"}, key
    table = (copy / "results.md").read_text()
    assert "Not finished, left out of every mean above: hard Second-Order SF seed 1." in table
    # the reproduction's time is the runs' own (this call trained nothing)
    walls = [
        json.loads((copy / "runs" / Path(r["run_dir"]).name / "summary.json").read_text())
        for r in collected
        if r["model"] != "random"  # the random baseline is no run
    ]
    own = sum(w["wall_time_s"] for w in walls) / 60
    assert f"sum to {own:.1f} min over {len(walls)} runs, whichever call trained them" in table


@pytest.mark.slow
def test_reacher_pipeline_reports_episode_returns(tmp_path):
    """preset=reacher_fast: the same table, in returns per episode, beside the Reacher columns."""
    pytest.importorskip("metaworld")
    out = tmp_path / "reacher"
    proc = _reproduce("preset=reacher_fast", f"output_dir={out}", "workers=2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    table = (out / "results.md").read_text()
    assert table.startswith("# Reacher") and "Mean return per episode" in table
    assert "(-78.48)" in table and "(-10.25)" in table and "(-6.87)" in table
    assert "7,318" in table  # the paper's parameter count beside ours
    with open(out / "curves.csv") as f:
        rows = list(csv.DictReader(f))
    values = [(int(r["frames"]), float(r["episode_return_last1000"])) for r in rows]
    finite = [v for _, v in values if v == v]
    # returns of 150-step episodes at -0.1..-0.6 m per step
    assert len(finite) > len(values) / 2 and all(-151 < v < 0 for v in finite)
    # nan only before the first episode can have ended (150 steps of each of the 8 envs)
    assert all(frames < 150 * 8 for frames, v in values if v != v)
    with open(out / "cells.csv") as f:
        cells = list(csv.DictReader(f))
    assert len(cells) == 24
    assert all(-151 < float(c["score"]) < 0 for c in cells)
    for variant in ("easy", "hard"):
        for phase in ("train", "transfer"):
            assert (out / f"curves_{variant}_{phase}.png").read_bytes()[:4] == b"\x89PNG"


def test_rejects_overrides_of_an_unknown_variant(tmp_path):
    from torchrl_sosf.experiments.config import ConfigError
    from torchrl_sosf.paper.reproduce import ReproduceConfig, reproduce

    rc = ReproduceConfig(
        output_dir=str(tmp_path), variant_overrides={"medium": {"model.num_policies": 4}}
    )
    with pytest.raises(
        ConfigError,
        match=r"variant_overrides keys must be variants \('easy', 'hard'\), got \['medium'\]",
    ):
        reproduce(rc)
    assert not (tmp_path / "results.md").exists()


def test_rejects_an_unknown_environment(tmp_path):
    proc = _reproduce("environment=doom", f"output_dir={tmp_path}", timeout=120)
    assert proc.returncode == 2
    assert "environment must be one of ('axes', 'reacher'), got 'doom'" in proc.stderr


def test_reacher_preset_trains_the_env_reacher_setting():
    """preset=reacher reproduces on the learnable setting of ``env=reacher``: every env, loop and
    model setting of examples/configs/env/reacher.yaml, the same frames and eps schedule."""
    from omegaconf import OmegaConf

    from torchrl_sosf.experiments.config import flatten_config

    configs = ROOT / "examples" / "configs"
    env_group = flatten_config(
        OmegaConf.to_container(OmegaConf.load(configs / "env" / "reacher.yaml"))
    )
    presets = ROOT / "examples" / "paper_configs" / "reproduce" / "preset"  # reproduce.py's only
    preset = OmegaConf.to_container(OmegaConf.load(presets / "reacher.yaml"))
    assert preset["train_frames"] == env_group.pop("collector.total_frames")
    assert preset["train_annealing_frames"] == env_group.pop("exploration.annealing_frames")
    for key in ("env.name", "env.variant", "env.goals"):  # set per run by reproduce.py
        env_group.pop(key)
    # its defaults list picks loss=paper, which the preset's `loss: paper` matches
    # (after the section's schema)
    assert env_group.pop("defaults") == ["reacher_schema@env", {"override /loss": "paper"}]
    assert preset["loss"] == "paper"
    assert env_group, "env/reacher.yaml has no settings left to compare"
    assert {k: preset["overrides"].get(k) for k in env_group} == env_group
    # easy: one head per train goal (the task id), as on Axes; hard: one head
    assert preset["variant_overrides"] == {"easy": {"model.num_policies": 4}}
    # the paper-literal reproduction stays available, on the paper's env and losses
    paper = OmegaConf.load(presets / "reacher_paper.yaml")
    assert paper.overrides["env.action_repeat"] == 1 and paper.overrides["model.reconstruction"]
    assert paper.overrides["env.observation_norm"] == "none"
    assert paper.train_frames == 300_000 and paper.output_dir.endswith("paper_literal")


def test_reacher_checks_hold_every_seed_to_the_greedy_reach_target():
    from torchrl_sosf.paper.reproduce import _checks

    scores = {("hard", "train", "linear"): [-2.2, -2.1], ("hard", "train", "second_order"): [-2.5]}
    greedy = {
        ("hard", "train", "linear"): [1.0, 0.8125],
        ("hard", "train", "second_order"): [1.0, 0.75],
        ("hard", "transfer", "second_order"): [0.1],  # no target for transfer
        ("hard", "train", "random"): [0.0],
    }
    rows = [r for r in _checks(scores, 60.0, "reacher", greedy) if "greedy goal reached" in r]
    assert rows == [
        "| Linear SF, hard train: greedy goal reached >= 80 % (every seed) | 100 %, 81 % | PASS |",
        "| Second-Order SF, hard train: greedy goal reached >= 80 % (every seed) "
        "| 100 %, 75 % | FAIL |",
    ]
