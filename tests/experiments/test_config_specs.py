"""One declaration per config field: the tests are generated from the declarations.

Every field of ``TrainConfig`` carries a ``setting()``; for each one a bad value is built
from its declared type, range or choices and ``validate`` must name the field, the allowed
values and the value. ``check_resumable`` must let exactly the resumable fields change.
A new field is covered by these tests as soon as it is declared.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from typing import Any

import pytest
from omegaconf import OmegaConf

from torchrl_sosf.envs import AxesEnv, axes
from torchrl_sosf.experiments.config import (
    ENV_CONFIGS,
    ConfigError,
    Setting,
    TrainConfig,
    as_dict,
    check_resumable,
    setting,
    settings,
    validate,
)
from torchrl_sosf.modules.exploration import LAMBDA_NOISES
from torchrl_sosf.modules.models import ACTIVATIONS
from torchrl_sosf.objectives.sf_loss import LOSS_FUNCTIONS

SPECS = settings()


def _leaves(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        out += _leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else [prefix + k]
    return out


def _config_for(path: str) -> TrainConfig:
    """The default config whose env section holds ``path`` (an env's own field: that env)."""
    owner = SPECS[path].only_env if path.startswith("env.") else None
    return TrainConfig(env=ENV_CONFIGS[owner]()) if owner else TrainConfig()


def _set(cfg: Any, path: str, value: Any) -> None:
    *sections, name = path.split(".")
    for s in sections:
        cfg = getattr(cfg, s)
    setattr(cfg, name, value)


def _bad_values(spec: Setting) -> list[Any]:
    """Values the declaration refuses: outside the range, not a choice, of the wrong type."""
    if spec.choices is not None:
        return ["no-such-choice", 3]
    if spec.accept is not None:
        return ["tpu", 0]
    if spec.type is bool:
        return ["yes", 1]
    if spec.type is str:
        return [3]
    bad: list[Any] = [True, "1"]  # a bool, a string
    if not spec.nullable:
        bad.append(None)
    if spec.type is int:
        bad.append(2.5)
        if spec.low is not None:
            bad.append(int(spec.low) - (0 if spec.low_open else 1))
        if spec.high is not None:
            bad.append(int(spec.high) + (0 if spec.high_open else 1))
    else:
        bad += [float("nan"), float("inf")]
        if spec.low is not None:
            bad.append(spec.low if spec.low_open else spec.low - 0.5)
        if spec.high is not None:
            bad.append(spec.high if spec.high_open else spec.high + 0.5)
    return bad


def _edge_values(spec: Setting) -> list[Any]:
    """Values the declaration accepts: every choice, the closed ends of the range."""
    if spec.choices is not None:
        return list(spec.choices)
    good: list[Any] = [None] if spec.nullable else []
    if spec.type is bool:
        return good + [True, False]
    if spec.type is int:
        low = (int(spec.low) + spec.low_open) if spec.low is not None else -3
        return good + [low, low + 1000]
    if spec.type is float:
        eps = 1e-9
        low = spec.low + (eps if spec.low_open else 0) if spec.low is not None else -2.5
        high = spec.high - (eps if spec.high_open else 0) if spec.high is not None else low + 7
        return good + [low, high, int(math.ceil(low))] if math.ceil(low) <= high else good
    return good


def test_every_field_is_declared_once_with_a_setting():
    # settings() walks the dataclasses: every leaf of the config has exactly one declaration
    # (each env's section has its own fields: the union over the envs)
    leaves = {
        leaf for cls in ENV_CONFIGS.values() for leaf in _leaves(as_dict(TrainConfig(env=cls())))
    }
    assert sorted(SPECS) == sorted(leaves)
    assert len(SPECS) >= 60
    for path, spec in SPECS.items():
        # a list-valued field (env.spawn_regions) is checked by its own `accept`
        assert spec.type in (int, float, str, bool) or spec.accept is not None, path
        assert spec.doc and spec.describe(), path
        default = as_dict(_config_for(path))
        for part in path.split("."):
            default = default[part]
        assert spec.allows(default), f"{path}: the default {default!r} is refused"


def test_a_field_without_setting_is_refused():
    @dataclasses.dataclass
    class Good:
        steps: int = setting(3, "steps", low=1)
        scale: float | None = setting(None, "a scale", low=0, low_open=True)

    spec = settings(Good)
    assert (spec["steps"].type, spec["steps"].nullable) == (int, False)
    assert (spec["scale"].type, spec["scale"].nullable) == (float, True)
    assert spec["scale"].describe() == "a number > 0 or null"

    @dataclasses.dataclass
    class Bad:
        steps: int = 3

    with pytest.raises(TypeError, match=r"Bad\.steps has no setting\(\)"):
        settings(Bad)


@pytest.mark.parametrize("path", sorted(SPECS))
def test_validate_refuses_a_bad_value_of_every_field(path):
    spec = SPECS[path]
    bad = _bad_values(spec)
    assert bad, path
    for value in bad:
        cfg = _config_for(path)
        _set(cfg, path, value)
        with pytest.raises(ConfigError) as err:
            validate(cfg)
        assert str(err.value) == f"{path} must be {spec.describe()}, got {value!r}"


@pytest.mark.parametrize("path", sorted(SPECS))
def test_the_declared_edges_are_accepted(path):
    spec = SPECS[path]
    for value in _edge_values(spec):
        assert spec.allows(value), (path, value)


def test_the_choices_are_the_librarys_constants():
    assert SPECS["env.variant"].choices == axes.VARIANTS == AxesEnv.VARIANTS
    assert SPECS["env.goals"].choices == axes.GOAL_SETS == AxesEnv.GOAL_SETS
    assert SPECS["env.random_region"].choices == axes.RANDOM_REGIONS
    assert SPECS["model.encoder_activation"].choices == tuple(ACTIVATIONS)
    assert SPECS["loss.loss_function"].choices == LOSS_FUNCTIONS
    lambda_kinds = [k for k in SPECS["exploration.kind"].choices if k.startswith("lambda_")]
    assert lambda_kinds == [f"lambda_{n}" for n in LAMBDA_NOISES]


def test_the_messages_read_as_before():
    # the wording each kind of declaration produces (tests/experiments/test_config_validation.py
    # checks these through the Hydra scripts)
    expected = {
        "env.name": "one of ('axes', 'reacher', 'doom')",
        "env.random_prob": "in [0, 1]",
        "env.max_restarts": "an integer >= 0 (0: no restarts)",
        "env.step_timeout": "a number of seconds > 0 or null",
        "env.parallel": "true or false",
        "model.beta": "a number >= 0 (0: linear SF, 1: second-order)",
        "model.rank": "a positive integer or null",
        "loss.gamma": "in [0, 1)",
        "optim.max_grad_norm": "a number > 0 or null",
        "target.tau": "in (0, 1)",
        "collector.num_workers": "a positive integer",
        "eval.interval_frames": "an integer >= 0",
        "transfer.lr_factor": "a number > 0",
        "device": "one of 'cpu', 'cuda', 'cuda:N', 'auto'",
    }
    assert {path: SPECS[path].describe() for path in expected} == expected


def test_resumable_fields_are_the_run_control_ones():
    resumable = {path for path, spec in SPECS.items() if spec.resumable}
    assert resumable == {
        "resume",
        "progress",
        "progress_position",
        "output_dir",
        "device",
        "optim.compile",
        "checkpoint_interval_frames",
        "checkpoint_buffer",
        "on_nonfinite",
        "collector.total_frames",
        "collector.backend",
        "collector.num_workers",
        "collector.ray_address",
        "env.max_restarts",
        "env.step_timeout",
        "logger.backend",
        "logger.project",
        "logger.wandb_mode",
    }


def _changed(value: Any) -> Any:
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value + 1
    return f"{value}-changed"


@pytest.mark.parametrize("path", sorted(SPECS))
def test_check_resumable_follows_the_declarations(path, tmp_path):
    saved = as_dict(_config_for(path))
    cfg = _config_for(path)
    old = saved
    for part in path.split("."):
        old = old[part]
    _set(cfg, path, _changed(old))
    if SPECS[path].resumable:
        check_resumable(saved, cfg, tmp_path)
    else:
        with pytest.raises(ConfigError) as err:
            check_resumable(saved, cfg, tmp_path)
        assert str(err.value).startswith(f"resume: {path} is {_changed(old)!r} ")
        assert f"in {tmp_path} was written with {path}={old!r};" in str(err.value)


def test_check_resumable_refuses_a_field_the_checkpoint_does_not_know():
    saved = as_dict(TrainConfig())
    saved["model"]["width"] = 3  # written by another version of the config
    with pytest.raises(ConfigError, match=r"resume: model\.width is None .* model\.width=3;"):
        check_resumable(saved, TrainConfig(), "runs/x")


def test_structured_config_keeps_working():
    # Hydra's path: OmegaConf schema from the dataclasses, YAML-like overrides merged in
    schema = OmegaConf.structured(TrainConfig)
    merged = OmegaConf.merge(schema, OmegaConf.from_dotlist(["env.variant=easy", "seed=4"]))
    validate(merged)  # a DictConfig validates like the dataclass
    cfg = OmegaConf.to_object(merged)
    assert isinstance(cfg, TrainConfig) and (cfg.env.variant, cfg.seed) == ("easy", 4)
    merged.model.beta = -1.0
    with pytest.raises(ConfigError, match=r"^model\.beta must be a number >= 0"):
        validate(merged)
    with pytest.raises(Exception, match="num_envs"):  # the type comes from the annotation
        OmegaConf.merge(schema, OmegaConf.from_dotlist(["env.num_envs=many"]))


def test_the_config_imports_without_the_optional_extras():
    # the README's main command installs no extra: the config (and train.py) must not need
    # MuJoCo / Metaworld / ViZDoom to import
    code = (
        "import sys\n"
        "for name in ('mujoco', 'metaworld', 'vizdoom'):\n"
        "    sys.modules[name] = None  # any import of them raises ImportError\n"
        "import torchrl_sosf.experiments.config as config\n"
        "import torchrl_sosf.experiments.loop\n"
        "print(config.settings()['env.observation_norm'].choices)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "('none', 'centred')" in proc.stdout
