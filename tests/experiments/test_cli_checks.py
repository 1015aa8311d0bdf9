"""What the command line refuses before any work starts, as one ``error:`` line: keys added
with ``+``, a batch larger than the buffer or the memory, a run with no update, a model of
another env, an unreadable checkpoint; and the transfer default that works."""

from __future__ import annotations

import contextlib
import io
import pickle
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import CheckpointError, load_checkpoint
from torchrl_sosf.experiments.cli import check_cli_config, run_from_cli
from torchrl_sosf.experiments.config import (
    ConfigError,
    TrainConfig,
    register_configs,
    register_loss_setups,
    validate,
)
from torchrl_sosf.experiments.guards import check_memory
from torchrl_sosf.experiments.loop import run

ROOT = Path(__file__).resolve().parents[2]
register_configs()
register_loss_setups()  # train.yaml's `loss` group


def _cfg(out: Path, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = 256, 128
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 1, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 5
    for path, value in overrides.items():
        setattr(cfg, path, value)
    return cfg


def _compose(name: str, *overrides: str):
    with initialize_config_dir(str(ROOT / "examples" / "configs"), version_base="1.3"):
        return compose(name, overrides=list(overrides), return_hydra_config=False)


def _cli_error(cfg, model_choice: str | None = None) -> str:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit:
        check_cli_config(cfg, model_choice=model_choice)
    assert exit.value.code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


@pytest.mark.parametrize(
    "override, message",
    [
        ("+optim.lrr=5", "error: unknown key 'optim.lrr' (added with +): did you mean optim.lr?"),
        ("+foo=1", "error: unknown key 'foo' (added with +)"),
    ],
)
def test_keys_added_with_plus_are_refused(override, message):
    assert _cli_error(_compose("train", override)).startswith(message)


def test_known_keys_pass():
    check_cli_config(_compose("train", "optim.lr=0.5", "env=reacher"), model_choice="linear")


def test_a_doom_model_on_axes_is_refused():
    line = _cli_error(_compose("train", "model=doom_cpu_linear"), model_choice="doom_cpu_linear")
    assert "model=doom_cpu_linear is a Doom model" in line and "env.name is 'axes'" in line
    assert "model=linear or model=second_order" in line


def test_batch_size_must_fit_the_buffer():
    cfg = TrainConfig()
    cfg.optim.batch_size = 100_000_000
    with pytest.raises(ConfigError, match=r"optim\.batch_size must be <= buffer\.size \(100000\)"):
        validate(cfg)
    cfg.optim.batch_size, cfg.buffer.size = 256, 10
    with pytest.raises(ConfigError, match=r"optim\.batch_size must be <= buffer\.size \(10\)"):
        validate(cfg)


def test_a_run_without_a_single_update_is_refused():
    cfg = TrainConfig()
    cfg.collector.total_frames = 100
    with pytest.raises(
        ConfigError,
        match=r"collector\.total_frames must be >= collector\.init_random_frames \(5000\)",
    ):
        validate(cfg)
    cfg.collector.total_frames = 4097  # the last batch ends at frame 5120: it updates
    validate(cfg)


def test_memory_estimate_refuses_a_buffer_larger_than_the_machine():
    cfg = TrainConfig()
    env = builders.make_env(cfg.env, num_envs=1, seed=0)
    per_transition = check_memory(cfg, env, available=10**12)  # fits: returns the estimate
    assert 40 < per_transition < 2_000  # bytes per Axes transition, as stored
    cfg.buffer.size = 10**9
    cfg.optim.batch_size = 256
    with pytest.raises(ConfigError, match=r"buffer\.size=1000000000 needs about .* GB"):
        check_memory(cfg, env, available=8 * 2**30)


@pytest.mark.parametrize("kind", ["truncated", "garbage", "foreign"])
def test_a_bad_checkpoint_is_one_error_line_naming_the_file(tmp_path, kind):
    good = run(_cfg(tmp_path / "train"))
    path = tmp_path / "checkpoint.pt"
    if kind == "truncated":
        data = good.checkpoint.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "garbage":
        path.write_bytes(b"this is not a checkpoint\n" * 10)
    else:
        torch.save({"weights": torch.zeros(3)}, path)  # someone else's torch file
    with pytest.raises(CheckpointError, match=str(path)):
        if kind == "foreign":
            builders_cfg = _cfg(tmp_path / "transfer", mode="transfer")
            builders_cfg.transfer.checkpoint = str(path)
            run(builders_cfg)
        else:
            load_checkpoint(path)
    cfg = _cfg(tmp_path / "transfer", mode="transfer")
    cfg.transfer.checkpoint = str(path)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit:
        run_from_cli(cfg)
    assert exit.value.code == 2
    (line,) = err.getvalue().strip().splitlines()
    assert line.startswith("error: transfer.checkpoint: ") and str(path) in line


def test_a_corrupt_resume_checkpoint_names_the_file(tmp_path):
    run(_cfg(tmp_path))
    (tmp_path / "checkpoint.pt").write_bytes(pickle.dumps("x")[:3])
    with pytest.raises(CheckpointError, match=str(tmp_path / "checkpoint.pt")):
        run(_cfg(tmp_path, resume=True))


def test_transfer_default_breaks_the_rank_one_init():
    """docs/results/axes: init_noise=0 leaves A = L R^T at rank one (near-random scores)."""
    cfg = TrainConfig(mode="transfer")
    cfg.transfer.checkpoint = "unused.pt"
    assert cfg.transfer.init_noise == 0.1
    env = builders.make_env(cfg.env, num_envs=1, seed=0)
    torch.manual_seed(0)
    loss = builders.make_loss(cfg, builders.make_model(cfg, env))
    a = loss.reward_model.matrix()
    assert torch.linalg.matrix_rank(a) > 1


@pytest.mark.parametrize(
    "script, groups",
    [
        ("train.py", {"env", "loss", "model"}),
        ("train_doom.py", {"env", "model", "preset"}),
        ("transfer.py", {"env", "loss", "model"}),
    ],
)
def test_help_lists_the_scripts_own_groups_without_schema_nodes(script, groups):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    listing = out.stdout.split("(group=option)", 1)[1].split("== Config ==", 1)[0]
    listed = {line.split(":")[0] for line in listing.strip().splitlines()}
    assert listed == groups, listing
    assert "_schema" not in listing and "env: axes, doom, reacher" in listing
