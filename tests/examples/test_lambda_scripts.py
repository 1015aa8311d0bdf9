"""The Figure 5 / Figure 6 commands at their fast presets: outputs exist and are well formed."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_sosf.experiments.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _script(name: str, tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="0", PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / name),
            "preset=fast",
            f"output_dir={tmp_path / 'out'}",
            f"runs_dir={tmp_path / 'runs'}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
            *overrides,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=900,
    )


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    assert path.stat().st_size > 5_000, path


@pytest.mark.slow
def test_lambda_map_fast(tmp_path):
    proc = _script("lambda_map.py", tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "out"
    z = 8  # the default second-order model
    for run in ("half_random", "deterministic"):
        for i in range(z):
            _png(out / f"lambda_map_{run}_entry{i}.png")
    rows = _csv(out / "lambda_score.csv")
    assert len(rows) == 2 * (z + 4) and {r["run"] for r in rows} == {"half_random", "deterministic"}
    assert {r["entry"] for r in rows} == {
        *map(str, range(z)),
        "trace",
        "reward_std",
        "inner_trace",
        "inner_reward_std",
    }
    assert all(math.isfinite(float(r["variance_score"])) for r in rows)
    data = json.loads((out / "lambda_map.json").read_text())
    assert sorted(r["run"] for r in data["runs"]) == ["deterministic", "half_random"]
    assert all(
        set(r["scores"]) == {"variance", "diag_max", "trace", "reward_std"} for r in data["runs"]
    )
    assert 0 <= data["best_entry"] < z
    assert all(-30 < r["score"] < 0 for r in data["runs"])
    md = (out / "lambda_score.md").read_text()
    assert "| reward std sigma (the score) |" in md and md.count("\n| ") >= z + 8
    ckpt = tmp_path / "runs" / "hard" / "seed0" / "half_random" / "checkpoint.pt"
    assert ckpt.is_file()
    # a second call with reuse=true re-draws from the same runs without training
    mtime = ckpt.stat().st_mtime
    proc = _script("lambda_map.py", tmp_path, "reuse=true")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert ckpt.stat().st_mtime == mtime and "reused runs" in (out / "lambda_score.md").read_text()


@pytest.mark.slow
def test_exploration_transfer_fast(tmp_path):
    proc = _script("exploration_transfer.py", tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "out"
    _png(out / "transfer_axes.png")
    kinds = ["egreedy", "lambda_uniform", "variance_bonus"]  # preset/fast.yaml
    runs = _csv(out / "transfer_axes_runs.csv")
    assert sorted((r["kind"], r["seed"]) for r in runs) == sorted(
        (k, s) for k in kinds for s in ("0", "1")
    )
    for r in runs:
        assert -30 < float(r["auc"]) < 0 and -30 < float(r["final_score"]) < 0
        # each transfer re-learned from its seed's source checkpoint
        config = Path(r["run_dir"]) / "config.yaml"
        text = config.read_text()
        assert f"kind: {r['kind']}" in text and f"source_seed{r['seed']}" in text
    summary = json.loads((out / "transfer_axes.json").read_text())["summary"]
    assert set(summary) == set(kinds)
    curves = _csv(out / "transfer_axes_curves.csv")
    assert {int(c["frames"]) for c in curves} == {1024, 2048, 3072}
    md = (out / "transfer_axes.md").read_text()
    assert all(f"`{k}`" in md for k in kinds)


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve their annotations through it
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("kinds", ["egreedy", "boltzmann"], "kinds must be a non-empty list of"),
        ("env", "doom", "env must be one of"),
        ("seeds", [], "seeds must name at least one seed"),
        ("train_frames", 0, r"train_frames must be an integer >= 1 or null \(the env's\), got 0"),
        ("loss", "fast", r"loss must be one of \('paper', 'sf_dqn'\), got 'fast'"),
        ("transfer_mode", "psi", r"transfer_mode must be one of \('reward', 'sf', 'finetune'\)"),
    ],
)
def test_exploration_transfer_rejects_bad_config(tmp_path, field, value, match):
    script = _load("exploration_transfer")
    cfg = script.ExplorationTransferConfig(output_dir=str(tmp_path), runs_dir=str(tmp_path))
    setattr(cfg, field, value)
    with pytest.raises(ConfigError, match=match):
        script.main_impl(cfg)
    assert not any(tmp_path.iterdir())  # nothing trained or written


def test_exploration_transfer_runs_the_named_set_up_and_transfer_mode(tmp_path):
    """loss=sf_dqn transfer_mode=finetune: every run gets the set-up's fields, the
    transfers their mode; the default is the committed figure's (paper, reward)."""
    script = _load("exploration_transfer")
    ec = script.ExplorationTransferConfig(loss="sf_dqn", transfer_mode="finetune")
    script._validate(ec)
    train = script._config(ec, 0, tmp_path, {})
    assert (train.model.phi_norm, train.loss.q_td_weight, train.loss.double_q) == ("l2", 1.0, True)
    default = script.ExplorationTransferConfig()
    script._validate(default)
    assert script._config(default, 0, tmp_path, {}).model.phi_norm == "none"
    assert (default.loss, default.transfer_mode) == ("paper", "reward")


def test_exploration_transfer_on_reacher_uses_the_learnable_setting(tmp_path):
    """env=reacher: the settings of env=reacher (examples/configs/env/reacher.yaml) and the
    Reacher budget; explicit frames win over the env's."""
    script = _load("exploration_transfer")
    cfg = script.ExplorationTransferConfig(env="reacher", transfer_frames=4096)
    script._validate(cfg)
    assert (cfg.train_frames, cfg.train_annealing_frames) == (200_000, 75_000)
    assert (cfg.transfer_frames, cfg.transfer_annealing_frames) == (4096, 50_000)
    run = script._config(cfg, 3, tmp_path, {"exploration.kind": "lambda_uniform"})
    assert (run.env.name, run.env.variant, run.seed) == ("reacher", "hard", 3)
    assert (run.env.action_repeat, run.env.observation_norm, run.env.observe_mocap) == (
        3,
        "centred",
        True,
    )
    assert not run.model.reconstruction and (run.model.z_factor, run.model.num_hidden) == (4, 2)
    assert (run.optim.updates_per_batch, run.collector.frames_per_batch) == (64, 512)
    assert run.exploration.kind == "lambda_uniform"
    # Axes keeps its own budget and the env group's settings, which are TrainConfig's defaults
    axes = script.ExplorationTransferConfig()
    script._validate(axes)
    assert (axes.train_frames, axes.transfer_frames) == (200_000, 150_000)
    assert script.env_settings("axes")["env.num_envs"] == 64


@pytest.mark.parametrize(
    "field, value", [("random_prob", 0.0), ("grid_cells", 0), ("inner_cells", 9)]
)
def test_lambda_map_rejects_bad_config(tmp_path, field, value):
    script = _load("lambda_map")
    cfg = script.LambdaMapConfig(output_dir=str(tmp_path), runs_dir=str(tmp_path))
    setattr(cfg, field, value)
    with pytest.raises(ConfigError, match=field):
        script.main_impl(cfg)
