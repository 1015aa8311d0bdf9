"""Each env has its own config section: what a run lists, what is refused, what old
configs (every env's fields in one list) still do."""

from __future__ import annotations

import inspect
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from torchrl_sosf.experiments.config import (
    ENV_CONFIGS,
    AxesEnvConfig,
    ConfigError,
    DoomEnvConfig,
    EnvConfig,
    ReacherEnvConfig,
    TrainConfig,
    as_dict,
    check_resumable,
    env_config,
    own_env_fields,
)
from torchrl_sosf.experiments.loop import to_config

ROOT = Path(__file__).resolve().parents[2]
COMMON = {f.name for f in fields(EnvConfig)}


def _old_layout(cfg: TrainConfig) -> dict:
    """``cfg`` as a config written before the sections: every env's fields, the other
    envs' at their defaults."""
    saved = as_dict(cfg)
    for cls in ENV_CONFIGS.values():
        for f in fields(cls):
            saved["env"].setdefault(f.name, f.default)
    return saved


def test_each_section_holds_the_common_fields_and_only_its_envs():
    own = {name: {f.name for f in fields(cls)} - COMMON for name, cls in ENV_CONFIGS.items()}
    assert own["axes"] == {"observation", "arena_scale", "random_region", "random_prob"}
    assert own["reacher"] == {"action_repeat", "action_scale", "observation_norm", "observe_mocap"}
    assert {"scenario", "door_mode", "threads", "terminal_frame"} <= own["doom"]
    assert not (own["axes"] & own["reacher"] or own["axes"] & own["doom"])
    for name, cls in ENV_CONFIGS.items():
        assert cls().name == name and isinstance(env_config(name), cls)


def test_another_envs_field_is_refused_naming_its_env():
    with pytest.raises(ConfigError, match=r"env\.door_mode is an option of env\.name='doom'"):
        env_config("axes", door_mode="none")
    cfg = TrainConfig()
    with pytest.raises(
        ConfigError, match=r"env\.observe_mocap is an option of env\.name='reacher'"
    ):
        cfg.env.observe_mocap = True  # would be ignored by an Axes run
    with pytest.raises(ConfigError, match=r"env\.doors is no env field"):
        cfg.env.doors = "none"


def test_a_section_of_another_env_name_is_refused():
    from torchrl_sosf.experiments.config import validate

    cfg = TrainConfig(env=AxesEnvConfig(name="doom"))
    with pytest.raises(ConfigError, match=r"env\.name must be 'axes' .* env=doom on the command"):
        validate(cfg)


def test_a_bare_env_config_gets_its_envs_defaults():
    cfg = to_config(TrainConfig(env=EnvConfig(name="doom", num_envs=2)))
    assert type(cfg.env) is DoomEnvConfig and cfg.env.num_envs == 2
    assert cfg.env.door_mode == DoomEnvConfig().door_mode


@pytest.mark.parametrize("name", sorted(ENV_CONFIGS))
def test_a_config_of_the_old_layout_loads_and_resumes(name, tmp_path):
    cfg = TrainConfig(env=env_config(name, num_envs=4))
    old = _old_layout(cfg)
    assert len(old["env"]) > len(as_dict(cfg)["env"])  # it lists the other envs' fields
    loaded = to_config(old)
    assert type(loaded.env) is ENV_CONFIGS[name] and as_dict(loaded) == as_dict(cfg)
    check_resumable(old, cfg, tmp_path)  # the same experiment
    cfg.env.max_steps += 1
    with pytest.raises(ConfigError, match=r"resume: env\.max_steps is"):
        check_resumable(old, cfg, tmp_path)


def test_an_old_config_with_another_envs_field_set_is_refused():
    old = _old_layout(TrainConfig())
    old["env"]["door_mode"] = "none"  # an Axes run could never have had this
    with pytest.raises(ConfigError, match=r"env\.door_mode is an option of env\.name='doom'"):
        own_env_fields(old["env"])


def test_doom_env_gets_every_field_it_takes_by_name():
    """The Doom section's fields that DoomEnv takes reach it; the others run the games, pick
    the map or the curriculum. A new field is either a DoomEnv argument or listed here."""
    from torchrl_sosf.envs.doom import DoomEnv
    from torchrl_sosf.experiments.builders import doom_env_kwargs

    takes = set(inspect.signature(DoomEnv.__init__).parameters)
    section = {f.name for f in fields(DoomEnvConfig)}
    runs_the_games = {"parallel", "threads", "max_steps", "num_envs", "max_restarts"}
    assert section - takes - COMMON - runs_the_games == {
        "goal_distance_start",  # the curriculum (builders.apply_spawn_curriculum)
        "goal_distance_frames",
        "door_mode",  # the built-in layout's option
    }
    cfg = DoomEnvConfig(goal_item="Medikit", min_goal_distance=64, terminal_frame="black")
    kwargs = doom_env_kwargs(cfg)
    assert set(kwargs) == (section & takes) - {"scenario"}
    assert (kwargs["goal_item"], kwargs["min_goal_distance"]) == ("Medikit", 64.0)
    assert kwargs["terminal_frame"] == "black"


def test_reacher_env_gets_its_sections_fields():
    from torchrl_sosf.envs import ReacherEnv
    from torchrl_sosf.experiments.builders import constructor_kwargs

    cfg = ReacherEnvConfig(action_repeat=3, observe_mocap=True, max_steps=150)
    kwargs = constructor_kwargs(cfg, ReacherEnv)
    assert kwargs == {
        "variant": "hard",
        "goals": "train",
        "max_steps": 150,
        "action_repeat": 3,
        "action_scale": 0.01,
        "observation_norm": "none",
        "observe_mocap": True,
    }


@pytest.mark.parametrize(
    "script, overrides, listed, absent",
    [
        ("train.py", [], {"observation", "arena_scale"}, {"door_mode", "observe_mocap"}),
        ("train.py", ["env=reacher"], {"observe_mocap"}, {"door_mode", "observation"}),
        ("train_doom.py", [], {"door_mode", "threads"}, {"observation", "observe_mocap"}),
    ],
)
def test_cfg_job_lists_the_runs_own_env_fields(script, overrides, listed, absent):
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *overrides, "--cfg", "job"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    env = out.stdout.split("\nenv:\n", 1)[-1] if out.stdout.startswith("env:") else out.stdout
    env_block = env.split("\nmodel:", 1)[0]
    keys = {line.split(":")[0].strip() for line in env_block.splitlines() if line.startswith("  ")}
    assert listed <= keys and not (absent & keys), keys
