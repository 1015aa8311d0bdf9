"""End to end: examples/train.py and examples/transfer.py, and config validation."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import pytest
import torch

from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate

ROOT = Path(__file__).resolve().parents[2]
SMALL = [
    "collector.total_frames=6144",
    "collector.init_random_frames=1024",
    "optim.updates_per_batch=4",
    "eval.interval_frames=3072",
    "eval.steps=30",
    "progress=false",
]


def _script(run_script, name: str, *overrides: str) -> subprocess.CompletedProcess:
    return run_script(f"examples/{name}", *overrides, hydra=True, env={"HYDRA_FULL_ERROR": "0"})


@pytest.fixture(scope="module")
def trained(tmp_path_factory, run_script):
    out = tmp_path_factory.mktemp("train")
    proc = _script(run_script, "train.py", *SMALL, f"output_dir={out}", "seed=1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_train_script_writes_results(trained):
    out, proc = trained
    assert "score:" in proc.stdout and f"results written to {out}" in proc.stdout
    assert "parameters" in proc.stdout + proc.stderr
    for name in ("metrics.csv", "summary.json", "checkpoint.pt", "config.yaml"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert int(rows[-1]["frames"]) == 6144
    learned = [r for r in rows if r["train/loss_psi"]]
    assert learned and all(float(r["train/loss_psi"]) >= 0 for r in learned)
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["frames"] == 6144 and summary["updates"] == 4 * 6
    )  # learning starts once 1024 frames are in
    assert -30 < summary["score_reward_per_step_last_window"] < 0
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["config"]["model"]["beta"] == 1.0 and ckpt["frames"] == 6144
    # the CSV logger of torchrl wrote the same scalars
    assert any((out / "logs").rglob("*.csv"))


@pytest.mark.parametrize("mode", ["reward", None])
def test_transfer_script_relearns_what_its_mode_says(trained, tmp_path, run_script, mode):
    """transfer.mode=reward re-learns only o, L, R; the script's default, finetune, every
    parameter (the encoder, heads and decoder too)."""
    out, _ = trained
    proc = _script(
        run_script,
        "transfer.py",
        *SMALL,
        f"transfer.checkpoint={out / 'checkpoint.pt'}",
        f"output_dir={tmp_path}",
        *([f"transfer.mode={mode}"] if mode else []),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "transfer score:" in proc.stdout
    before = torch.load(out / "checkpoint.pt", weights_only=False)["model"]
    after = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert after["config"]["env"]["goals"] == "test"
    assert after["config"]["exploration"]["annealing_frames"] == 200_000
    changed = {k for k in before if not torch.equal(before[k], after["model"][k])}
    if mode == "reward":
        assert changed == {"reward.o", "reward.L", "reward.R"}
    else:
        assert after["config"]["transfer"]["mode"] == "finetune"
        assert changed == set(before)


@pytest.mark.parametrize(
    "override, field",
    [
        ("model.feature_dim=0", "model.feature_dim"),
        ("loss.gamma=1.0", "loss.gamma"),
        ("env.variant=medium", "env.variant"),
        ("exploration.eps_end=1.5", "exploration.eps_end"),
        ("mode=transfer", "transfer.checkpoint"),
    ],
)
def test_bad_values_fail_early_with_the_field_name(override, field, run_script):
    proc = _script(run_script, "train.py", override, "progress=false")
    assert proc.returncode == 2
    assert field in proc.stderr and "must be" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "override, fragment",
    [("model.widht=3", "widht"), ("model.feature_dim=abc", "feature_dim")],
)
def test_unknown_keys_and_wrong_types_are_rejected_by_the_schema(override, fragment, run_script):
    proc = _script(run_script, "train.py", override)
    assert proc.returncode != 0
    assert fragment in proc.stderr


BAD = [
    ("model.feature_dim", 0),
    ("model.feature_dim", -2),
    ("loss.gamma", -0.1),
    ("loss.gamma", 1.0),
    ("env.variant", "medium"),
    ("env.goals", "val"),
    ("env.name", "atari"),
    ("optim.lr", 0.0),
    ("optim.update_scheme", "sometimes"),
    ("target.kind", "polyak"),
    ("target.tau", 1.0),
    ("collector.frames_per_batch", 1000),  # not a multiple of env.num_envs=64
    ("model.rank", 0),
    ("model.beta", -1.0),
    ("device", "tpu"),
]


@pytest.mark.parametrize("path, value", BAD)
def test_validate_names_the_field(path, value):
    cfg = TrainConfig()
    section, _, name = path.rpartition(".")
    setattr(getattr(cfg, section) if section else cfg, name, value)
    with pytest.raises(ConfigError, match=path.replace(".", r"\.") + " must be"):
        validate(cfg)


def test_default_config_is_valid():
    validate(TrainConfig())


def test_train_script_runs_on_reacher(tmp_path, run_script):
    pytest.importorskip("metaworld", reason="needs the reacher extra")
    proc = _script(
        run_script,
        "train.py",
        "env=reacher",
        *SMALL,
        "collector.total_frames=2048",
        f"output_dir={tmp_path}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ckpt["config"]["env"]["name"] == "reacher"
    assert (
        ckpt["config"]["optim"]["lr"] == 5e-4 and ckpt["config"]["exploration"]["eps_end"] == 0.05
    )
    # hard: ee xyz + goal xyz + the mocap target's offset (env=reacher: observe_mocap)
    assert ckpt["model"]["encoder.0.weight"].shape[1] == 9
    env_cfg = ckpt["config"]["env"]
    assert (env_cfg["action_repeat"], env_cfg["observation_norm"]) == (3, "centred")
    assert ckpt["model"]["psi_head.4.bias"].shape[0] == 9 * 8  # 9 actions x z, two hidden layers
    assert ckpt["model"]["psi_head.0.weight"].shape[0] == 32  # z_factor 4: hidden width 4z
    # env=reacher trains without the reconstruction loss (docs/results/reacher): no decoder
    assert ckpt["config"]["model"]["reconstruction"] is False
    assert not any(key.startswith("decoder.") for key in ckpt["model"])
    # every metrics record and the summary carry the goal-reached rate beside the return
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    for column in ("train/episode_return", "train/goal_reached", "eval/goal_reached"):
        assert column in rows[-1], column
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("goal_reached_last_window", "eval_goal_reached", "eval_episode_return"):
        assert key in summary, key
    reached = summary["eval_goal_reached"]
    assert reached != reached or 0 <= reached <= 1  # nan when no eval episode ended
    # benchmarks/reacher_greedy_eval.py reads the checkpoint back
    egl = {"MUJOCO_GL": "egl"}
    proc = run_script(
        "benchmarks/reacher_greedy_eval.py",
        str(tmp_path / "checkpoint.pt"),
        "--nudged-episodes",
        "4",
        env=egl,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    greedy = json.loads(proc.stdout.strip().splitlines()[-1])
    assert 0 <= greedy["greedy_reached_reset"] <= 1 and greedy["greedy_return_reset"] < 0
    # the trained model drives the GIF of examples/rendering/render_reacher.py
    gif = tmp_path / "trained.gif"
    proc = run_script(
        "examples/rendering/render_reacher.py",
        "--gif",
        str(gif),
        "--goal",
        "2",
        "--gif-width",
        "64",
        "--gif-height",
        "48",
        "--every",
        "10",
        "--checkpoint",
        str(tmp_path / "checkpoint.pt"),
        env=egl,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trained model" in proc.stdout and gif.read_bytes()[:6] == b"GIF89a"
