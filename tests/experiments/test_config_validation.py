"""Bad overrides through the real Hydra scripts: each fails early, naming the field.

tests/examples/test_scripts.py covers a few (feature_dim, gamma, variant, eps_end, a misspelt key);
this list covers the rest of the schema, the run-control fields (resume, on_nonfinite,
collector backends, env restarts) and transfer.py. All cases run in *one* subprocess that
executes ``examples/<script>.py`` once per case (Hydra, schema and ``validate`` as on the
command line), to keep the test short.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from torchrl_sosf.experiments.config import ConfigError, DoomEnvConfig, TrainConfig, validate

ROOT = Path(__file__).resolve().parents[2]

# (script, overrides, text the error must contain: the field)
BAD = [
    ("train.py", "collector.backend=mpi", "collector.backend must be one of"),
    # another env's option (each env has its own section)
    (
        "train.py",
        "env.door_mode=none",
        "env.door_mode is an option of env=doom, not of this run's env=axes",
    ),
    ("train.py", "env=reacher env.observation=paper", "env.observation is an option of env=axes"),
    ("train.py", "collector.num_workers=0", "collector.num_workers must be a positive integer"),
    ("train.py", "collector.num_workers=two", "collector.num_workers"),
    (
        "train.py",
        "collector.backend=multi_sync collector.num_workers=3",
        "env.num_envs must be a multiple of collector.num_workers (3)",
    ),
    ("train.py", "on_nonfinite=ignore", "on_nonfinite must be one of ('stop', 'skip')"),
    ("train.py", "resume=maybe", "resume"),
    ("train.py", "env.max_restarts=-1", "env.max_restarts must be an integer >= 0"),
    ("train.py", "env.step_timeout=0", "env.step_timeout must be a number of seconds > 0"),
    ("train.py", "env.step_timeout=soon", "env.step_timeout"),
    ("train.py", "checkpoint_interval_frames=0", "checkpoint_interval_frames must be a positive"),
    ("train.py", "collector.total_frames=-5", "collector.total_frames must be a positive"),
    (
        "train.py",
        "collector.init_random_frames=-1",
        "collector.init_random_frames must be an integer >= 0",
    ),
    (
        "train.py",
        "collector.frames_per_batch=1000",
        "collector.frames_per_batch must be a multiple",
    ),
    ("train.py", "env.num_envs=0", "env.num_envs must be a positive"),
    ("train.py", "env.name=atari", "env.name must be one of"),
    ("train.py", "env.goals=val", "env.goals must be one of"),
    ("train.py", "optim.lr=-1", "optim.lr must be a number > 0"),
    ("train.py", "optim.max_grad_norm=0", "optim.max_grad_norm must be a number > 0 or null"),
    ("train.py", "optim.update_scheme=sometimes", "optim.update_scheme must be one of"),
    ("train.py", "target.tau=0", "target.tau must be in (0, 1)"),
    ("train.py", "target.kind=polyak", "target.kind must be one of"),
    ("train.py", "model.encoder_activation=gelu", "model.encoder_activation must be one of"),
    ("train.py", "model.rank=0", "model.rank must be a positive integer or null"),
    ("train.py", "model.beta=-1", "model.beta must be a number >= 0"),
    ("train.py", "model.phi_norm=batch", "model.phi_norm must be one of ('none', 'l2',"),
    ("train.py", "loss.reward_weight=-1", "loss.reward_weight must be a number >= 0"),
    ("train.py", "loss.reconstruction_weight=-0.5", "loss.reconstruction_weight must be a"),
    ("train.py", "loss.reward_scale=0", "loss.reward_scale must be a number > 0"),
    ("train.py", "loss.sf_td_weight=-1", "loss.sf_td_weight must be a number >= 0"),
    ("train.py", "loss=paper loss.sf_td_weight=0", "loss.sf_td_weight must be > 0 unless loss.q"),
    ("train.py", "loss.sf_n_step=true", "loss.sf_n_step must be false unless loss.n_steps > 1"),
    (
        "train.py",
        "loss.sf_n_step=true loss.n_steps=5 loss.terminal=absorbing",
        "loss.n_steps must be 1 unless loss.terminal is 'stop'",
    ),
    ("train.py", "loss=paper loss.n_steps=5", "1 unless loss.q_td_weight > 0 or loss.sf_n_step"),
    ("train.py", "eval.steps=0", "eval.steps must be a positive"),
    ("train.py", "exploration.eps_init=2", "exploration.eps_init must be in [0, 1]"),
    ("train.py", "logger.backend=mlflow", "logger.backend must be one of"),
    ("train.py", "device=tpu", "device must be one of"),
    ("train.py", "restart=true", "restart"),  # unknown top-level key
    ("train.py", "collector.workers=2", "workers"),  # unknown key in a section
    ("transfer.py", "transfer.lr_factor=0", "transfer.lr_factor must be a number > 0"),
    ("transfer.py", "transfer.checkpoint=/nonexistent/checkpoint.pt", "no checkpoint at"),
]

_HARNESS = r"""
import contextlib, io, json, runpy, sys
results = []
for script, overrides, run_dir in json.loads(sys.argv[1]):
    err, code = io.StringIO(), 0
    sys.argv = [script, *overrides.split(), "progress=false", f"hydra.run.dir={run_dir}"]
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            runpy.run_path(script, run_name="__main__")
        except SystemExit as e:
            code = e.code
    results.append([code, err.getvalue()])
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def outcomes():
    cases = [
        [str(ROOT / "examples" / script), overrides, tempfile.mkdtemp(prefix="hydra-")]
        for script, overrides, _ in BAD
    ]
    env = dict(os.environ, HYDRA_FULL_ERROR="0", PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", _HARNESS, json.dumps(cases)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("i", range(len(BAD)), ids=[f"{s}:{o}" for s, o, _ in BAD])
def test_bad_override_fails_naming_the_field(outcomes, i):
    code, stderr = outcomes[i]
    _, _, expected = BAD[i]
    assert code not in (0, None), stderr
    assert expected in stderr, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) <= 10, stderr


@pytest.mark.parametrize(
    "path, value, message",
    [
        ("collector.backend", "mpi", "collector.backend must be one of"),
        ("collector.num_workers", 0, "collector.num_workers must be a positive integer"),
        ("on_nonfinite", "warn", "on_nonfinite must be one of"),
        ("resume", "yes", "resume must be true or false"),
        ("env.parallel", 1, "env.parallel must be true or false"),
        ("env.max_restarts", -1, "env.max_restarts must be an integer >= 0"),
        ("env.step_timeout", 0.0, "env.step_timeout must be a number of seconds > 0 or null"),
        ("env.step_timeout", float("nan"), "env.step_timeout must be a number of seconds > 0"),
    ],
)
def test_validate_checks_the_run_control_fields(path, value, message):
    cfg = TrainConfig(env=DoomEnvConfig()) if path == "env.parallel" else TrainConfig()
    section, _, name = path.rpartition(".")
    setattr(getattr(cfg, section) if section else cfg, name, value)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate(cfg)


def test_multi_process_shapes_must_split_over_the_workers():
    cfg = TrainConfig()
    cfg.collector.backend, cfg.collector.num_workers = "multi_async", 2
    validate(cfg)  # 64 envs, 1024 frames: 2 x 32 envs
    cfg.env.num_envs, cfg.collector.frames_per_batch = 6, 6 * 5
    cfg.collector.num_workers = 4
    with pytest.raises(
        ConfigError, match=r"env\.num_envs must be a multiple of collector\.num_workers \(4\)"
    ):
        validate(cfg)


@pytest.mark.parametrize(
    "field, value, message",
    [
        (
            "td_trains_encoder",
            True,
            "loss.td_trains_encoder must be false unless optim.update_scheme",
        ),
        ("q_td_weight", 1.0, "loss.q_td_weight must be 0 unless optim.update_scheme is 'joint'"),
    ],
)
def test_encoder_td_options_need_joint_updates(field, value, message):
    cfg = TrainConfig()
    cfg.optim.update_scheme = "alternating"
    setattr(cfg.loss, field, value)
    with pytest.raises(ConfigError, match=message):
        validate(cfg)
    cfg.optim.update_scheme = "joint"
    validate(cfg)  # the same value with joint updates is fine


def test_n_step_returns_need_loss_q_and_stop_terminals():
    cfg = TrainConfig()
    cfg.loss.n_steps = 5
    with pytest.raises(ConfigError, match=r"loss\.n_steps must be 1 unless loss\.q_td_weight > 0"):
        validate(cfg)
    cfg.loss.q_td_weight = 1.0
    validate(cfg)
    cfg.loss.terminal = "absorbing"
    with pytest.raises(
        ConfigError, match=r"loss\.n_steps must be 1 unless loss\.terminal is 'stop'"
    ):
        validate(cfg)
    cfg.loss.n_steps = 0
    with pytest.raises(ConfigError, match=r"loss\.n_steps must be a positive integer, got 0"):
        validate(cfg)


def test_q_td_weight_must_be_non_negative():
    cfg = TrainConfig()
    cfg.loss.q_td_weight = -1.0
    with pytest.raises(ConfigError, match=r"loss\.q_td_weight must be a number >= 0"):
        validate(cfg)


@pytest.mark.parametrize(
    "threads, message",
    [
        (-1, "env.threads must be an integer >= 0"),
        (1.5, "env.threads must be an integer >= 0"),
        (5, "env.threads must be <= env.num_envs (4; 0: one per game)"),
    ],
)
def test_doom_threads_are_a_count_of_at_most_the_games(threads, message):
    cfg = TrainConfig(env=DoomEnvConfig(num_envs=4, max_steps=300))
    cfg.collector.frames_per_batch = 64
    validate(cfg)  # the default, 0: one thread per game
    cfg.env.threads = 4
    validate(cfg)
    cfg.env.threads = threads
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate(cfg)


def test_conv_hidden_is_a_pixel_model_field():
    cfg = TrainConfig()
    cfg.model.conv_hidden = 256
    with pytest.raises(ConfigError, match="model.conv_hidden must be 0 unless env.name is 'doom'"):
        validate(cfg)
    cfg.env = DoomEnvConfig(num_envs=4, max_steps=300)
    cfg.collector.frames_per_batch = 64
    validate(cfg)
    cfg.model.conv_hidden_activation = "cube"
    with pytest.raises(ConfigError, match="model.conv_hidden_activation must be one of"):
        validate(cfg)


def test_head_input_is_a_pixel_model_field():
    cfg = TrainConfig()
    cfg.model.head_input = "hidden"
    with pytest.raises(
        ConfigError, match="model.head_input must be 'phi' unless env.name is 'doom'"
    ):
        validate(cfg)
    cfg.env = DoomEnvConfig(num_envs=4, max_steps=300)
    cfg.collector.frames_per_batch = 64
    validate(cfg)
    cfg.model.head_input = "trunk"
    with pytest.raises(ConfigError, match=r"model.head_input must be one of \('phi', 'hidden'\)"):
        validate(cfg)
