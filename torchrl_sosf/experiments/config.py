"""Structured (dataclass) configs of the training and transfer runs, and their validation.

Hydra merges the YAML files of ``examples/configs`` into these dataclasses, so an
unknown key or a value of the wrong type fails before any work starts;
:func:`validate` then checks ranges and choices and names the offending field.
Defaults follow Appendix D of the paper.

Every field is declared once, with :func:`setting`: its default, a one-line doc, its
range or choices (taken from the library's own constants, e.g.
:data:`torchrl_sosf.envs.axes.VARIANTS`) and whether a resumed run may change it.
Its type is the annotation. :func:`validate` and :func:`check_resumable` read these
declarations (:func:`settings`), so adding a field is one edit::

    warmup_frames: int = setting(0, "frames before the first update", low=0)

Only constraints between fields (``eps_end <= eps_init``, ``frames_per_batch`` a
multiple of ``num_envs``, ...) are written out in :func:`validate`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import re
import typing
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Optional

from torchrl_sosf._validation import is_int, is_number
from torchrl_sosf.envs.axes import (
    DEFAULT_ARENA_SCALE,
    GOAL_SETS,
    OBSERVATIONS,
    RANDOM_REGIONS,
    VARIANTS,
)
from torchrl_sosf.envs.options import DOOR_MODES, GOAL_DISTANCE_METRICS, OBSERVATION_NORMS
from torchrl_sosf.modules.exploration import LAMBDA_NOISES
from torchrl_sosf.modules.feature_norm import FEATURE_NORMS
from torchrl_sosf.modules.models import ACTIVATIONS
from torchrl_sosf.modules.value_operator import HEAD_INPUTS
from torchrl_sosf.objectives.sf_loss import LOSS_FUNCTIONS, TERMINAL_MODES

__all__ = [
    "ConfigError",
    "Setting",
    "setting",
    "settings",
    "EnvConfig",
    "AxesEnvConfig",
    "ReacherEnvConfig",
    "DoomEnvConfig",
    "ENV_CONFIGS",
    "env_config",
    "env_section",
    "own_env_fields",
    "ModelConfig",
    "LossConfig",
    "OptimConfig",
    "TargetConfig",
    "CollectorConfig",
    "ExplorationConfig",
    "BufferConfig",
    "EvalConfig",
    "LoggerConfig",
    "TransferConfig",
    "TrainConfig",
    "validate",
    "check_resumable",
    "as_dict",
    "flatten_config",
    "register_configs",
    "ENV_NAMES",
    "LOSS_SETUPS",
    "loss_setup",
    "register_loss_setups",
    "EXPLORATION_KINDS",
    "COLLECTOR_BACKENDS",
    "LOGGER_BACKENDS",
]

# choices that belong to the experiments layer (the library's own come from its modules)
ENV_NAMES: tuple[str, ...] = ("axes", "reacher", "doom")
EXPLORATION_KINDS: tuple[str, ...] = (
    "egreedy",  # TorchRL's EGreedyModule
    "ez_greedy",  # EzGreedyModule: random actions held for a zeta-distributed time
    *(f"lambda_{noise}" for noise in LAMBDA_NOISES),  # LambdaNoiseExploration(noise=...)
    "variance_bonus",  # VarianceBonusExploration
)
COLLECTOR_BACKENDS: tuple[str, ...] = ("single", "multi_sync", "multi_async", "ray")

# Named learning set-ups (``loss=<name>`` in examples/train.py, ``loss`` in reproduce.py):
# the dotted fields each one sets. "paper": Section 3.2's routing as written (the
# dataclass defaults). "sf_dqn": the same four losses plus a DQN's TD loss on the implied
# Q (Double DQN targets, into encoder and heads, o and A fixed in it) and L2-normalised
# features; it learns Axes-easy z = 8 where "paper" hovers (docs/results/axes).
# transfer.mode: what a transfer run re-learns (docs/transfer.md)
TRANSFER_MODES = ("reward", "sf", "finetune")

LOSS_SETUPS: dict[str, dict[str, Any]] = {
    "paper": {"model.phi_norm": "none", "loss.q_td_weight": 0.0, "loss.double_q": False},
    "sf_dqn": {"model.phi_norm": "l2", "loss.q_td_weight": 1.0, "loss.double_q": True},
}


def loss_setup(name: str) -> dict[str, Any]:
    """The fields of the named set-up ``name`` of :data:`LOSS_SETUPS`, nested by section
    (a Hydra node).

    Examples:
        >>> loss_setup("sf_dqn")["loss"]
        {'q_td_weight': 1.0, 'double_q': True}
        >>> loss_setup("fast")
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: loss must be one of ('paper', 'sf_dqn'), got 'fast'
    """
    if name not in LOSS_SETUPS:
        raise ConfigError(f"loss must be one of {tuple(LOSS_SETUPS)}, got {name!r}")
    node: dict[str, Any] = {}
    for dotted, value in LOSS_SETUPS[name].items():
        section, key = dotted.split(".")
        node.setdefault(section, {})[key] = value
    return node


LOGGER_BACKENDS: tuple[str, ...] = ("csv", "tensorboard", "wandb", "none")


class ConfigError(ValueError):
    """A config value outside its allowed range; the message names the field.

    A ``ValueError``, so callers that catch bad arguments in general catch it too.

    Examples:
        >>> try:
        ...     validate(TrainConfig(env=EnvConfig(name="atari")))
        ... except ValueError as err:
        ...     print(type(err).__name__, err)
        ConfigError env.name must be one of ('axes', 'reacher', 'doom'), got 'atari'
    """


@dataclass(frozen=True)
class Setting:
    """What one config field accepts: the declaration :func:`setting` attaches to it.

    ``type`` (``int``, ``float``, ``str`` or ``bool``) and ``nullable`` come from the
    field's annotation (``Optional[...]``: ``None`` is allowed); :func:`settings` fills
    them in. A number must lie in ``[low, high]`` (``low_open`` / ``high_open``: the
    end is excluded; ``None``: unbounded).

    Examples:
        >>> spec = settings()["target.tau"]
        >>> spec.type, spec.low, spec.high, spec.describe()
        (<class 'float'>, 0, 1, 'in (0, 1)')
        >>> spec.allows(0.01), spec.allows(1.0)
        (True, False)
        >>> settings()["model.rank"].describe()
        'a positive integer or null'
    """

    doc: str
    choices: Optional[tuple[Any, ...]] = None
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    unit: str = ""  # "a number of <unit> > 0"
    hint: str = ""  # appended to the message in parentheses
    resumable: bool = False  # a resumed run may change it (run control, not the experiment)
    allowed: Optional[str] = None  # the message's "must be ..." text, when `accept` decides
    accept: Optional[Callable[[Any], bool]] = None  # a custom test of the value
    only_env: Optional[str] = None  # an option of this env.name only: others keep the default
    type: Any = None
    nullable: bool = False
    default: Any = None

    def allows(self, value: Any) -> bool:
        """Whether ``value`` is a valid value of the field."""
        if value is None and (self.nullable or self.choices is not None):
            return self.choices is None or None in self.choices
        if self.choices is not None:
            try:
                return value in self.choices
            except TypeError:
                return False
        if self.accept is not None:
            return self.accept(value)
        if self.type is bool or self.type is str:
            return isinstance(value, self.type)
        if not (is_int(value) if self.type is int else is_number(value)):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def describe(self) -> str:
        """The allowed values, as the error message words them (``"a positive integer"``)."""
        if self.allowed is not None:
            text = self.allowed
        elif self.choices is not None:
            text = f"one of {self.choices}"
        elif self.type is bool:
            text = "true or false"
        elif self.type is str:
            text = "a string"
        elif self.low is not None and self.high is not None:
            left = "(" if self.low_open else "["
            right = ")" if self.high_open else "]"
            kind = "an integer " if self.type is int else ""
            text = f"{kind}in {left}{self.low:g}, {self.high:g}{right}"
        elif self.type is int and self.low == 1 and not self.low_open and self.high is None:
            text = "a positive integer"
        else:
            noun = "an integer" if self.type is int else "a number"
            if self.unit:
                noun += f" of {self.unit}"
            if self.low is not None:
                text = f"{noun} {'>' if self.low_open else '>='} {self.low:g}"
            elif self.high is not None:
                text = f"{noun} {'<' if self.high_open else '<='} {self.high:g}"
            else:
                text = noun
        if self.hint:
            text += f" ({self.hint})"
        if self.nullable and self.choices is None:
            text += " or null"
        return text


def setting(
    default: Any,
    doc: str,
    *,
    choices: Optional[tuple[Any, ...]] = None,
    low: Optional[float] = None,
    high: Optional[float] = None,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    hint: str = "",
    resumable: bool = False,
    allowed: Optional[str] = None,
    accept: Optional[Callable[[Any], bool]] = None,
    only_env: Optional[str] = None,
) -> Any:
    """A dataclass field with its default and its :class:`Setting` (in ``field.metadata``).

    OmegaConf and Hydra see an ordinary field with a default; :func:`validate` and
    :func:`check_resumable` read the setting.

    Examples:
        >>> @dataclass
        ... class Demo:
        ...     steps: int = setting(10, "steps per rollout", low=1)
        >>> Demo().steps, fields(Demo)[0].metadata["setting"].doc
        (10, 'steps per rollout')
    """
    spec = Setting(
        doc=doc,
        choices=None if choices is None else tuple(choices),
        low=low,
        high=high,
        low_open=low_open,
        high_open=high_open,
        unit=unit,
        hint=hint,
        resumable=resumable,
        allowed=allowed,
        accept=accept,
        only_env=only_env,
    )
    return field(default=default, metadata={"setting": spec})


def _is_doom_goal(value: Any) -> bool:
    return value in ("exit", "item") or (isinstance(value, str) and value.startswith("variable:"))


def _is_spawn_regions(value: Any) -> bool:
    try:
        return len(value) > 0 and all(len(r) == 4 and all(is_number(v) for v in r) for r in value)
    except TypeError:
        return False


def _is_device(value: Any) -> bool:
    return isinstance(value, str) and (
        value in ("cpu", "cuda", "auto") or value.startswith("cuda:")
    )


@dataclass
class EnvConfig:
    """The fields every environment has: which one, its goals, how many copies run side by
    side, and the simulator's fault tolerance.

    Each environment's own options live in its subclass (:class:`AxesEnvConfig`,
    :class:`ReacherEnvConfig`, :class:`DoomEnvConfig`, by name in :data:`ENV_CONFIGS`),
    so a run's config lists only its env's fields. A config file picks the class with
    its env group (``env=doom`` on the command line); :func:`env_config` builds one by
    name.

    Examples:
        >>> cfg = env_config("axes", variant="easy", num_envs=8)
        >>> type(cfg).__name__, cfg.goals, cfg.max_steps, cfg.observation
        ('AxesEnvConfig', 'train', 25, 'contextual')
        >>> env_config("reacher", random_region="x>0")
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: env.random_region is an option of
        env.name='axes', not of env.name='reacher'
    """

    name: str = setting("axes", "the environment", choices=ENV_NAMES)
    variant: str = setting("hard", "observation variant (Axes, Reacher)", choices=VARIANTS)
    goals: str = setting(
        "train", "goal set the episodes draw from (transfer: test)", choices=GOAL_SETS
    )
    num_envs: int = setting(64, "batch size of the (natively batched) env", low=1)
    max_steps: int = setting(25, "episode time limit (Axes: 25, Reacher: 150)", low=1)
    # fault tolerance (torchrl_sosf.envs.RestartingEnv): rebuild a crashed / hung simulator
    max_restarts: int = setting(
        100,
        "give up (re-raise) after this many simulator restarts; 0: no wrapper",
        low=0,
        hint="0: no restarts",
        resumable=True,
    )
    step_timeout: Optional[float] = setting(
        None,
        "seconds before a step/reset counts as hung (None: never)",
        low=0,
        low_open=True,
        unit="seconds",
        resumable=True,
    )

    def __setattr__(self, key: str, value: Any) -> None:
        # another env's field set on this section would be ignored: refuse it by name
        if key not in self.__dataclass_fields__:
            _refuse_foreign_env_field(key, getattr(self, "name", None))
        object.__setattr__(self, key, value)


@dataclass
class AxesEnvConfig(EnvConfig):
    """Axes (Appendix C.1): the observation layout, the arena and the half-random region.

    Examples:
        >>> AxesEnvConfig(variant="easy", observation="paper").observation
        'paper'
    """

    random_region: Optional[str] = setting(
        None, "Axes only: the half-random region (Section 4.5)", choices=RANDOM_REGIONS
    )
    random_prob: float = setting(
        0.5, "probability that an action in the random region is replaced", low=0, high=1
    )
    observation: str = setting(
        "contextual",
        "Axes observation layout: paper (easy R^8) or contextual (easy R^13); hard is R^4",
        choices=OBSERVATIONS,
    )
    arena_scale: Optional[float] = setting(
        DEFAULT_ARENA_SCALE,
        "Axes arena half-width in units of goal_radius (walls; null: unbounded lattice)",
        low=1,
    )


@dataclass
class ReacherEnvConfig(EnvConfig):
    """Reacher (Appendix C.2, ``ReacherEnv``): the action's size and repeat, the observation.

    The defaults are the paper-literal env; ``env=reacher`` (examples/configs/env/reacher.yaml)
    sets the learnable one (3 / centred / true).

    Examples:
        >>> ReacherEnvConfig(action_repeat=3).name
        'reacher'
    """

    name: str = setting("reacher", "the environment", choices=ENV_NAMES)
    action_repeat: int = setting(1, "Reacher: Metaworld steps per env step", low=1)
    action_scale: float = setting(
        0.01,
        "Reacher: mocap metres per step and unit of action",
        low=0,
        low_open=True,
    )
    observation_norm: str = setting(
        "none",
        "Reacher: none, or centred positions and scaled distances",
        choices=OBSERVATION_NORMS,
    )
    observe_mocap: bool = setting(
        False,
        "Reacher: append the hidden mocap target's offset from the hand",
    )


@dataclass
class DoomEnvConfig(EnvConfig):
    """Doom (Appendix C.3): how the games run, and the scenario: ``DoomEnv``'s arguments
    (:func:`doom_env_kwargs`; docs/envs/doom.md, "Bring your own map") and the spawn
    curriculum (``builders.apply_spawn_curriculum``; the training env only).

    Examples:
        >>> cfg = DoomEnvConfig(door_mode="none", num_envs=4)
        >>> cfg.name, cfg.scenario, cfg.door_mode
        ('doom', 'four_rooms', 'none')
    """

    name: str = setting("doom", "the environment", choices=ENV_NAMES)
    parallel: bool = setting(
        False, "doom with num_envs > 1: ParallelEnv (one process each) instead of DoomBatchEnv"
    )
    threads: int = setting(
        0,
        "doom with num_envs > 1: games of DoomBatchEnv played at once, by this many threads "
        "(0: one per game, at most the CPUs the process may use; 1: one after the other; "
        "an evaluation env of fewer games uses one per game)",
        low=0,
    )
    scenario: str = setting("four_rooms", "Doom scenario: four_rooms or a path to a .wad")
    map_name: str = setting("MAP01", "Doom map (lump name) inside the scenario")
    goal: str = setting(
        "exit",
        "Doom goal: exit, item, or variable:NAME (e.g. variable:AMMO2)",
        allowed="one of 'exit', 'item', 'variable:NAME' (e.g. 'variable:AMMO2')",
        accept=_is_doom_goal,
    )
    goal_reward: str = setting(
        "fixed",
        "Doom goal reward: fixed (+50) or delta (the goal variable's change)",
        choices=("fixed", "delta"),
    )
    agent_spawn: Optional[str] = setting(
        None,
        "Doom agent spawn: random | map | null (random if spawn regions are known)",
        choices=(None, "random", "map"),
    )
    goal_spawn: Optional[str] = setting(
        None,
        "Doom goal spawn: random | map | null (random for four_rooms, else map)",
        choices=(None, "random", "map"),
    )
    spawn_regions: Optional[list[Any]] = setting(
        None,
        "Doom spawn rectangles [[x0, y0, x1, y1], ...] in map units",
        allowed="null or a non-empty list of [x0, y0, x1, y1] rectangles",
        accept=_is_spawn_regions,
    )
    goal_item: str = setting("SOSFGoal", "Doom actor class summoned by goal_spawn=random")
    goal_item_radius: float = setting(
        20.0, "Doom goal item radius (map units)", low=0, low_open=True
    )
    # the spawn curriculum (builders.apply_spawn_curriculum; training env only, not eval)
    goal_distance_start: Optional[float] = setting(
        None,
        "Doom spawn curriculum: the goal spawns at most this far (map units) from the agent "
        "at frame 0, a limit that grows linearly to the whole map over goal_distance_frames "
        "(null: no curriculum, the paper's spawns)",
        low=0,
        low_open=True,
    )
    goal_distance_frames: int = setting(
        0,
        "Doom spawn curriculum: frames until the goal may spawn anywhere again (with "
        "goal_distance_start)",
        low=0,
    )
    goal_distance_metric: str = setting(
        "euclidean",
        "Doom: what the goal's spawn distances measure: euclidean (a straight line, through "
        "walls) or path (walking through the doors; four_rooms only)",
        choices=GOAL_DISTANCE_METRICS,
    )
    door_mode: str = setting(
        "raise",
        "Doom four_rooms: raise (the paper's doors: USE opens one, it closes again), open "
        "(stays open once used) or none (open doorways: a control, not the paper's task)",
        choices=DOOR_MODES,
    )
    min_goal_distance: float = setting(
        128.0, "Doom: least agent-goal distance at spawn (map units)", low=0
    )
    remove_map_pickups: bool = setting(False, "Doom, goal_spawn=random: drop the map's own pickups")
    terminal_frame: str = setting(
        "last",
        "Doom: the screen of the terminal state (goal reached): last (the frame before, "
        "as the engine left it) or black (an all-zero frame: the end is unmistakable)",
        choices=("last", "black"),
    )


# env.name -> its config class
ENV_CONFIGS: dict[str, type[EnvConfig]] = {
    "axes": AxesEnvConfig,
    "reacher": ReacherEnvConfig,
    "doom": DoomEnvConfig,
}


def _env_class(name: Any) -> type[EnvConfig]:
    if name not in ENV_CONFIGS:
        raise ConfigError(f"env.name must be one of {ENV_NAMES}, got {name!r}")
    return ENV_CONFIGS[name]


def env_config(name: str = "axes", /, **values: Any) -> EnvConfig:
    """The config of env ``name`` (its :data:`ENV_CONFIGS` class) with ``values`` set.

    Raises:
        ConfigError: an unknown ``name``, or a field of another env (naming the env it
            belongs to).

    Examples:
        >>> env_config("doom", num_envs=2, door_mode="none").door_mode
        'none'
        >>> env_config("atari")
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: env.name must be one of ('axes',
        'reacher', 'doom'), got 'atari'
    """
    cls = _env_class(name)
    if values.get("name", name) != name:
        raise ConfigError(f"env.name is {name!r} here, got {values['name']!r}")
    own = {f.name for f in fields(cls)}
    for key in values:
        if key not in own:
            _refuse_foreign_env_field(key, name)
    return cls(**{**values, "name": name})


def env_section(cfg: EnvConfig) -> EnvConfig:
    """``cfg`` as its env's class: a bare :class:`EnvConfig` (the common fields) gets its
    env's own fields at their defaults; an env's class is returned as it is.

    Examples:
        >>> type(env_section(EnvConfig(name="doom", num_envs=2))).__name__
        'DoomEnvConfig'
    """
    if type(cfg) is not EnvConfig:
        return cfg
    return env_config(cfg.name, **{f.name: getattr(cfg, f.name) for f in fields(EnvConfig)})


def _env_field_owner(key: str) -> str | None:
    """The env whose config declares ``key`` (``None``: none does)."""
    return next((n for n, c in ENV_CONFIGS.items() if key in {f.name for f in fields(c)}), None)


def _refuse_foreign_env_field(key: str, name: Any) -> None:
    owner = _env_field_owner(key)
    if owner is None:
        own = _env_fields(name) if name in ENV_CONFIGS else [f.name for f in fields(EnvConfig)]
        raise ConfigError(f"env.{key} is no env field (env.name={name!r} has {', '.join(own)})")
    raise ConfigError(f"env.{key} is an option of env.name={owner!r}, not of env.name={name!r}")


def _env_fields(name: Any) -> list[str]:
    return [f.name for f in fields(_env_class(name))]


def own_env_fields(env: dict[str, Any]) -> dict[str, Any]:
    """An env section (a plain dict, as a config file or a checkpoint holds it) reduced to
    the fields of its env, ``env["name"]`` (default ``"axes"``).

    Configs written before each env had its own class listed every env's fields: a field
    of another env at its default is dropped; set to anything else, it is refused.

    Raises:
        ConfigError: a field of another env that is not at its default, or an unknown
            ``name``.

    Examples:
        >>> own_env_fields({"name": "doom", "door_mode": "none", "observation": "contextual"})
        {'name': 'doom', 'door_mode': 'none'}
        >>> own_env_fields({"name": "doom", "observation": "paper"})
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: env.observation is an option of
        env.name='axes', not of env.name='doom'
    """
    name = env.get("name", "axes")
    own = set(_env_fields(name))
    out: dict[str, Any] = {}
    for key, value in env.items():
        if key in own:
            out[key] = value
            continue
        owner = _env_field_owner(key)
        default = None if owner is None else _settings(ENV_CONFIGS[owner])[key].default
        if owner is None or value != default:
            _refuse_foreign_env_field(key, name)
    return out


@dataclass
class ModelConfig:
    """The SF model (``make_sf_mlp``); ``beta=0`` is the linear SF baseline.

    Examples:
        >>> linear = ModelConfig(name="linear", beta=0.0)
        >>> linear.feature_dim, linear.reconstruction
        (8, True)
        >>> validate(TrainConfig(model=ModelConfig(beta=-1.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: model.beta must be a number >= 0
        (0: linear SF, 1: second-order), got -1.0
    """

    name: str = setting(
        "second_order",
        "label of the run; on Doom 'linear' / 'second_order' pick the conv preset (else beta)",
    )
    beta: float = setting(
        1.0, "weight of the second-order term", low=0, hint="0: linear SF, 1: second-order"
    )
    feature_dim: int = setting(8, "z, the number of features phi", low=1)
    z_factor: int = setting(
        1, "psi / Lambda hidden width = z_factor * z (1: the paper's 2,100 params on Axes)", low=1
    )
    num_hidden: int = setting(2, "hidden layers of the psi / Lambda pathways", low=0)
    rank: Optional[int] = setting(None, "inner dim f of A = L R^T (None: f = z)", low=1)
    observation_key: str = setting(
        "observation",
        "the env entry the (MLP) model reads; e.g. 'position' on Axes: a task-independent "
        "state for multi-task SFs and GPI (the goal then comes from task_id alone)",
    )
    num_policies: Optional[int] = setting(
        None,
        "multi-task SFs: one psi / Lambda head and reward row per training task (GPI "
        "transfer; Axes: 4, task = goal); None: one policy for all tasks",
        low=1,
    )
    encoder_activation: str = setting("relu", "non-linearity on phi", choices=tuple(ACTIVATIONS))
    phi_norm: str = setting(
        "none",
        "normalisation of phi after its activation (FeatureNorm: l2 bounds psi and Lambda by "
        "1 / (1 - gamma); none is the paper's)",
        choices=FEATURE_NORMS,
    )
    encoder_hidden_factor: int = setting(
        0,
        "0: one-layer encoder Linear(obs, z) (Section 4's weak encoder); k > 0: one ReLU "
        "hidden layer of k x the observation size before it (Appendix D)",
        low=0,
    )
    reconstruction: bool = setting(True, "decoder + reconstruction loss")
    conv_strides: str = setting(
        "dqn",
        "pixel (Doom) model: 'dqn' strides (4, 2, 1), or 'one' (stride 1 everywhere, the "
        "reading of Appendix D.3 that matches the paper's 343M parameters)",
        choices=("dqn", "one"),
    )
    reconstruct: str = setting(
        "stack",
        "pixel (Doom) model: the decoder reconstructs the whole frame stack, or only its "
        "newest frame (3 channels, as the paper's decoder; ~4x cheaper last layer)",
        choices=("stack", "newest"),
    )
    channels_last: bool = setting(
        False,
        "pixel (Doom) model: convolutions in the channels-last memory format (faster on "
        "CPU; equal to float rounding, not bit for bit)",
    )
    subpixel_decoder: bool = setting(
        False,
        "pixel (Doom) model: the decoder's transposed convolutions as stride-1 "
        "convolutions + pixel shuffle where the kernel is a multiple of the stride "
        "(the same parameters; equal to float rounding, not bit for bit)",
        only_env="doom",
    )
    conv_hidden: int = setting(
        0,
        "pixel (Doom) model: width of a hidden layer between the convolutions and phi "
        "(a DQN's 256-unit layer; 0: none, the paper's)",
        low=0,
        only_env="doom",
    )
    conv_hidden_activation: str = setting(
        "tanh",
        "pixel (Doom) model: the non-linearity of model.conv_hidden's layer",
        choices=tuple(ACTIVATIONS),
        only_env="doom",
    )
    head_input: str = setting(
        "phi",
        "pixel (Doom) model: what the psi and Lambda heads read: phi (the paper's) or "
        "hidden, the encoder's layer before phi (model.conv_hidden's; a DQN's wide "
        "Q-layer input)",
        choices=HEAD_INPUTS,
        only_env="doom",
    )


@dataclass
class LossConfig:
    """Discount and TD loss of :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`.

    Examples:
        >>> LossConfig()
        LossConfig(gamma=0.99, loss_function='l2', terminal='stop', td_trains_encoder=False,
                   q_td_weight=0.0, double_q=False, n_steps=1, sf_n_step=False,
                   lagged_reward=False, reward_scale=1.0, reconstruction_weight=1.0,
                   reward_weight=1.0, sf_td_weight=1.0, reconstruction_batch=0)
        >>> validate(TrainConfig(loss=LossConfig(loss_function="huber")))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: loss.loss_function must be one of
        ('l2', 'l1', 'smooth_l1'), got 'huber'
    """

    gamma: float = setting(0.99, "discount", low=0, high=1, high_open=True)
    loss_function: str = setting("l2", "TD loss of every term", choices=LOSS_FUNCTIONS)
    terminal: str = setting(
        "stop",
        "terminal transitions: stop (the recursion ends) | absorbing (s' repeats forever: "
        "SFs of the shared, non-terminating dynamics, for GPI; docs/concepts.md)",
        choices=TERMINAL_MODES,
    )
    td_trains_encoder: bool = setting(
        False,
        "the psi / Lambda TD losses train the encoder too (not the paper's; needs "
        "optim.update_scheme=joint)",
    )
    q_td_weight: float = setting(
        0.0,
        "weight of loss_q, the TD loss of the implied Q that also trains the encoder and "
        "the psi / Lambda heads (o, A fixed in it; not the paper's: 0; needs "
        "optim.update_scheme=joint)",
        low=0,
    )
    double_q: bool = setting(
        False,
        "Double DQN targets: the online networks pick a* at s', the lagged ones rate it "
        "(not the paper's)",
    )
    n_steps: int = setting(
        1,
        "n-step returns (NStepReturns, a collector postproc) for loss_q and, with "
        "loss.sf_n_step, the psi / Lambda targets: 1 is one-step TD; > 1 needs "
        "loss.q_td_weight > 0 or loss.sf_n_step",
        low=1,
    )
    sf_n_step: bool = setting(
        False,
        "n-step psi / Lambda targets over loss.n_steps steps (the cumulants of the whole "
        "window; Doom: with buffer.frame_once; not the paper's: one-step)",
    )
    lagged_reward: bool = setting(
        False,
        "a lagged copy of o and A rates a* in the targets, updated with the other target "
        "parameters (not the paper's: the online o and A)",
    )
    reward_scale: float = setting(
        1.0, "factor on the reward in the losses (values in scaled units)", low=0, low_open=True
    )
    reconstruction_weight: float = setting(1.0, "factor on loss_reconstruction", low=0)
    reward_weight: float = setting(1.0, "factor on loss_reward", low=0)
    sf_td_weight: float = setting(
        1.0,
        "factor on loss_psi and loss_lambda (0: the heads learn from loss_q alone, a "
        "control that is no longer SF; needs loss.q_td_weight > 0)",
        low=0,
    )
    reconstruction_batch: int = setting(
        0,
        "decode only this many transitions of each batch for loss_reconstruction (a cheaper "
        "subsample estimate, not the paper's; 0: the whole batch)",
        low=0,
    )


@dataclass
class OptimConfig:
    """Adam, the batch size and how many gradient steps each collected batch gets.

    Examples:
        >>> cfg = OptimConfig()
        >>> cfg.lr, cfg.batch_size, cfg.update_scheme
        (0.001, 256, 'joint')
        >>> validate(TrainConfig(optim=OptimConfig(lr=0.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: optim.lr must be a number > 0, got 0.0
    """

    # Appendix D.1 uses 2.5e-4 (with far more frames); 1e-3 reaches the same scores
    # within this default budget of 300k frames (docs/concepts.md#hyper-parameters).
    lr: float = setting(1e-3, "Adam learning rate", low=0, low_open=True)
    adam_eps: float = setting(1e-8, "Adam epsilon", low=0, low_open=True)
    fused: bool = setting(
        True, "fused Adam kernel: many small parameter tensors, less Python per step"
    )
    batch_size: int = setting(256, "transitions per gradient step", low=1)
    updates_per_batch: int = setting(
        32, "gradient steps per collected batch (1 per 32 frames)", low=1
    )
    # "joint": one optimiser on the sum of the four losses (the gradient routing
    # keeps psi/Lambda losses off the encoder either way);
    # "alternating": (psi, Lambda) and (encoder, decoder, o, A) take turns (Section 3.2).
    update_scheme: str = setting(
        "joint", "one optimiser, or two taking turns", choices=("alternating", "joint")
    )
    max_grad_norm: Optional[float] = setting(
        10.0, "gradient-norm clip per loss group (None: no clipping)", low=0, low_open=True
    )
    compile: bool = setting(
        False,
        "torch.compile the loss (faster once compiled, after minutes; not bit for bit with eager)",
        resumable=True,
    )


@dataclass
class TargetConfig:
    """Target network: Polyak averaging (``soft``) or a periodic copy (``hard``).

    Examples:
        >>> TargetConfig(kind="hard").period_frames
        25000
        >>> validate(TrainConfig(target=TargetConfig(tau=1.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: target.tau must be in (0, 1), got 1.0
    """

    kind: str = setting("soft", "Polyak averaging or periodic copy", choices=("hard", "soft"))
    period_frames: int = setting(
        25_000, "hard: copy online -> target every this many frames", low=1
    )
    tau: float = setting(
        0.01,
        "soft: target <- (1 - tau) * target + tau * online, every update",
        low=0,
        high=1,
        low_open=True,
        high_open=True,
    )


@dataclass
class CollectorConfig:
    """How many frames, in batches of how many, collected by which backend.

    Examples:
        >>> cfg = CollectorConfig(total_frames=20_000)
        >>> cfg.frames_per_batch, cfg.backend
        (1024, 'single')
        >>> validate(TrainConfig(collector=CollectorConfig(frames_per_batch=1000)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: collector.frames_per_batch must be a
        multiple of env.num_envs (64), got 1000
    """

    total_frames: int = setting(
        300_000, "frames of the run (may grow when a run is resumed)", low=1, resumable=True
    )
    frames_per_batch: int = setting(1_024, "= num_envs x steps per env per batch", low=1)
    init_random_frames: int = setting(
        5_000, "frames collected before the first update (eps is ~1 then)", low=0
    )
    backend: str = setting(
        "single",
        "single: one in-process Collector; multi_sync / multi_async: Collector("
        "num_collectors=N) worker processes; ray: Collector(backend='ray') (the `ray` extra)",
        choices=COLLECTOR_BACKENDS,
        resumable=True,
    )
    num_workers: int = setting(
        2, "collector processes of the multi_* / ray backends", low=1, resumable=True
    )
    ray_address: Optional[str] = setting(
        None, "ray: None starts a local cluster, else ray.init(address=...)", resumable=True
    )


@dataclass
class ExplorationConfig:
    """The exploration module and the schedule its strength is annealed on.

    Examples:
        >>> cfg = ExplorationConfig(kind="lambda_gaussian")
        >>> cfg.alpha_init, cfg.alpha_end, cfg.annealing_frames
        (2.0, 0.1, 250000)
        >>> validate(TrainConfig(exploration=ExplorationConfig(eps_init=0.05)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: exploration.eps_end must be <=
        exploration.eps_init (epsilon only decays), got 0.1
    """

    kind: str = setting(
        "egreedy",
        "egreedy, ez_greedy (EzGreedyModule: temporally-extended epsilon-greedy), lambda_* "
        "(LambdaNoiseExploration, Section 4.6) or variance_bonus (VarianceBonusExploration, "
        "docs/exploration.md)",
        choices=EXPLORATION_KINDS,
    )
    eps_init: float = setting(1.0, "epsilon at the start", low=0, high=1)
    eps_end: float = setting(
        0.1, "epsilon at the end (Appendix D.1, Axes; 0.05 on Reacher)", low=0, high=1
    )
    annealing_frames: int = setting(
        250_000, "all kinds anneal over this many frames (Appendix D)", low=1
    )
    alpha_init: float = setting(
        2.0, "lambda_*: noise scale of eps in Lambda_hat = (1 + eps) Lambda", low=0
    )
    alpha_end: float = setting(0.1, "lambda_*: the noise scale at the end", low=0)
    kappa_init: float = setting(1.0, "variance_bonus: weight of the reward-std bonus", low=0)
    kappa_end: float = setting(0.0, "variance_bonus: the weight at the end", low=0)
    ez_mu: float = setting(
        2.0, "ez_greedy: exponent of the zeta law of the hold durations (larger: shorter)", low=0
    )
    ez_max_duration: int = setting(100, "ez_greedy: the longest hold of a random action", low=1)


@dataclass
class BufferConfig:
    """Capacity (transitions) of the replay buffer.

    Examples:
        >>> BufferConfig().size
        100000
        >>> validate(TrainConfig(buffer=BufferConfig(size=0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: buffer.size must be a positive integer,
        got 0
    """

    size: int = setting(
        100_000,
        "capacity in transitions (uniform sampling: PrioritizedSampler is unavailable with "
        "torch 2.13)",
        low=1,
    )
    terminal_fraction: float = setting(
        0.0,
        "share of each sampled batch drawn among the terminated transitions (RareEventSampler: "
        "a sparse goal in every batch; 0: uniform replay)",
        low=0,
        high=1,
        high_open=True,
    )
    frame_once: bool = setting(
        False,
        "store each frame once and rebuild the pixel stacks of s, s' (and the n-step "
        "s_{t+k}) when sampled (FrameOnceReplayBuffer: ~7x less memory, the same samples)",
        only_env="doom",
    )


@dataclass
class EvalConfig:
    """Periodic greedy evaluation on a separate copy of the env.

    Examples:
        >>> EvalConfig(interval_frames=0).steps  # 0: only the final evaluation
        100
        >>> validate(TrainConfig(eval=EvalConfig(interval_frames=-1)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: eval.interval_frames must be an
        integer >= 0, got -1
    """

    interval_frames: int = setting(
        25_000, "greedy evaluation every this many frames (0: only the final one)", low=0
    )
    num_envs: int = setting(64, "copies of the env in an evaluation rollout", low=1)
    steps: int = setting(100, "steps per env of each evaluation rollout", low=1)


@dataclass
class LoggerConfig:
    """The TorchRL logger the scalars go to (``metrics.csv`` is always written).

    Examples:
        >>> LoggerConfig(backend="none").project
        'torchrl-sosf'
        >>> validate(TrainConfig(logger=LoggerConfig(backend="mlflow")))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: logger.backend must be one of
        ('csv', 'tensorboard', 'wandb', 'none'), got 'mlflow'
    """

    backend: str = setting("csv", "the TorchRL logger", choices=LOGGER_BACKENDS, resumable=True)
    project: str = setting("torchrl-sosf", "wandb project", resumable=True)
    wandb_mode: str = setting(
        "offline", "WANDB_MODE", choices=("offline", "online", "disabled"), resumable=True
    )


@dataclass
class TransferConfig:
    """Transfer to the test goals from a training checkpoint (docs/transfer.md).

    ``mode``: ``reward`` (Appendix E: re-learn only ``o`` and ``A``, the rest frozen;
    with a multi-task checkpoint, GPI over its policies, ``gpi``), ``sf`` (re-learn
    ``o``, ``A`` and keep learning psi and Lambda by TD under the new task's greedy
    policy, encoder and decoder frozen) or ``finetune`` (every parameter, from the
    checkpoint, with the training losses). ``sf`` and ``finetune`` use the ``loss``
    section and the target network of a training run; with a multi-task checkpoint they
    add the test tasks' reward rows, and task ``t`` retrains policy ``t mod
    num_policies`` (``gpi``: act with GPI over the policies, or with that one).

    Examples:
        >>> cfg = TrainConfig(mode="transfer")
        >>> cfg.transfer = TransferConfig(checkpoint="runs/train/checkpoint.pt")
        >>> validate(cfg)
        >>> cfg.transfer.init_value, cfg.transfer.init_noise, cfg.transfer.lr_factor
        (0.1, 0.1, 2.0)
        >>> validate(TrainConfig(mode="transfer"))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: transfer.checkpoint must be the path of
        a training checkpoint when mode=transfer, got None
    """

    checkpoint: Optional[str] = setting(None, "path to a training run's checkpoint.pt")
    mode: str = setting(
        "reward",
        "reward: re-learn o, A (Appendix E); sf: also psi, Lambda by TD, encoder frozen; "
        "finetune: every parameter, from the checkpoint",
        choices=TRANSFER_MODES,
    )
    init_value: float = setting(0.1, "o, L, R re-initialised to this constant")
    init_noise: float = setting(
        0.1,
        "std of the noise added to the constant init; 0 leaves A = L R^T rank one and "
        "transfer near random (docs/results/axes)",
        low=0,
    )
    lr_factor: float = setting(
        2.0, "transfer learning rate = lr_factor * optim.lr", low=0, low_open=True
    )
    gpi: bool = setting(
        True,
        "multi-task model (transfer.mode=reward): act with GPIPolicy over the training "
        "policies; false: the ablation, new task t acts with policy t mod num_policies alone",
    )


@dataclass
class TrainConfig:
    """A whole run: one sub-config per concern plus the run-control fields.

    Fields can be set by construction or by assignment (Hydra merges YAML into it the
    same way); :func:`validate` checks the result as a whole.

    Examples:
        >>> cfg = TrainConfig(seed=3, logger=LoggerConfig(backend="none"))
        >>> cfg.env.num_envs = 8
        >>> cfg.collector.frames_per_batch = 256
        >>> validate(cfg)
        >>> cfg.mode, cfg.seed, cfg.model.beta
        ('train', 3, 1.0)
        >>> cfg.env.num_envs = 100
        >>> validate(cfg)
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: collector.frames_per_batch must be a
        multiple of env.num_envs (100), got 256
    """

    env: EnvConfig = field(default_factory=AxesEnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)
    mode: str = setting("train", "train, or transfer (Appendix E)", choices=("train", "transfer"))
    seed: int = setting(0, "seed of torch, the envs and the collector", low=0)
    device: str = setting(
        "cpu",
        "cpu | cuda | cuda:N | auto",
        allowed="one of 'cpu', 'cuda', 'cuda:N', 'auto'",
        accept=_is_device,
        resumable=True,
    )
    output_dir: Optional[str] = setting(
        None, "None: Hydra's run dir, else runs/<time>", resumable=True
    )
    metric_window: int = setting(
        1_000,
        "mean reward per step over the last N steps (episode returns: N steps per env)",
        low=1,
    )
    progress: bool = setting(True, "tqdm progress bar", resumable=True)
    progress_position: int = setting(
        0, "tqdm row, when several runs share a terminal", low=0, resumable=True
    )
    checkpoint_interval_frames: int = setting(
        50_000, "write checkpoint.pt every this many frames", low=1, resumable=True
    )
    checkpoint_buffer: bool = setting(
        True,
        "checkpoints hold the replay buffer (bit-for-bit resume); false: model, optimisers "
        "and counters only (a small run folder), and a resumed run refills its buffer from "
        "scratch, updating again once it holds collector.init_random_frames transitions",
        resumable=True,
    )
    resume: bool = setting(
        False,
        "continue the run in output_dir from its checkpoint (fresh start if none)",
        resumable=True,
    )
    on_nonfinite: str = setting(
        "stop",
        "non-finite loss / gradient: stop (keep the last good checkpoint) | skip the batch",
        choices=("stop", "skip"),
        resumable=True,
    )


def settings(cls: type = TrainConfig) -> dict[str, Setting]:
    """Every field of a config dataclass, by dotted path, with its declared :class:`Setting`.

    Sub-configs (dataclass-typed fields) are walked; ``type`` and ``nullable`` are read
    from the annotations. A field declared without :func:`setting` is an error, so no
    field goes unchecked.

    Examples:
        >>> specs = settings()
        >>> specs["env.variant"].choices, specs["env.variant"].doc
        (('easy', 'hard'), 'observation variant (Axes, Reacher)')
        >>> sorted(path for path, spec in specs.items() if spec.resumable)[:3]
        ['checkpoint_buffer', 'checkpoint_interval_frames', 'collector.backend']
    """
    return dict(_settings(cls))


@functools.cache
def _settings(cls: type) -> dict[str, Setting]:
    hints = typing.get_type_hints(cls)
    out: dict[str, Setting] = {}
    for f in fields(cls):
        hint = hints[f.name]
        if hint is EnvConfig:  # the common fields, then each env's own (only_env: its name)
            section = dict(_settings(EnvConfig))
            for name, env_cls in ENV_CONFIGS.items():
                for k, v in _settings(env_cls).items():
                    section.setdefault(k, dataclasses.replace(v, only_env=name))
            out.update({f"{f.name}.{k}": v for k, v in section.items()})
            continue
        if is_dataclass(hint):
            out.update({f"{f.name}.{k}": v for k, v in _settings(hint).items()})
            continue
        spec = f.metadata.get("setting")
        if spec is None:
            raise TypeError(
                f"{cls.__name__}.{f.name} has no setting(): declare it as "
                f"`{f.name}: ... = setting(default, doc, ...)`"
            )
        args = typing.get_args(hint)
        nullable = type(None) in args
        base = next(a for a in args if a is not type(None)) if nullable else hint
        out[f.name] = dataclasses.replace(spec, type=base, nullable=nullable, default=f.default)
    return out


def _get(cfg: Any, path: str) -> Any:
    value = cfg
    for part in path.split("."):
        value = value[part] if isinstance(value, dict) else getattr(value, part)
    return value


def validate(cfg: Any) -> None:
    """Checks ranges and choices of a :class:`TrainConfig` (or an equivalent DictConfig).

    Each field is checked against its :func:`setting`, in declaration order; then the
    constraints between fields.

    Raises:
        ConfigError: naming the first bad field, its allowed values and the value got.

    Examples:
        >>> validate(TrainConfig())
        >>> bad = TrainConfig()
        >>> bad.loss.gamma = 1.0
        >>> validate(bad)
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: loss.gamma must be in [0, 1), got 1.0
    """

    def fail(path: str, allowed: str) -> None:
        raise ConfigError(f"{path} must be {allowed}, got {_get(cfg, path)!r}")

    if isinstance(cfg, TrainConfig) and type(cfg.env) is EnvConfig:  # the common fields only
        if not _settings(TrainConfig)["env.name"].allows(cfg.env.name):
            fail("env.name", _settings(TrainConfig)["env.name"].describe())
        cfg = dataclasses.replace(cfg, env=env_section(cfg.env))  # its env's defaults added
    env_name = _get(cfg, "env.name")
    for path, spec in _settings(TrainConfig).items():
        if path.startswith("env.") and spec.only_env not in (None, env_name):
            continue  # another env's field: not in this env's section
        if not spec.allows(_get(cfg, path)):
            fail(path, spec.describe())
        if path == "env.name":
            _check_env_section(cfg, fail)

    # constraints between fields, section by section
    _check_schedules(cfg, fail)
    _check_env_fields(cfg, fail, env_name)
    _check_loss_fields(cfg, fail, env_name)
    _check_budget(cfg, fail)
    _check_collector(cfg, fail)
    if _get(cfg, "mode") == "transfer" and not _get(cfg, "transfer.checkpoint"):
        fail("transfer.checkpoint", "the path of a training checkpoint when mode=transfer")
    if env_name == "doom":
        _check_doom_runs(cfg, fail)
        _check_doom_env(cfg, fail)


def _check_schedules(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """Exploration schedules only decay."""
    if _get(cfg, "exploration.eps_end") > _get(cfg, "exploration.eps_init"):
        fail("exploration.eps_end", "<= exploration.eps_init (epsilon only decays)")
    for name in ("alpha", "kappa"):
        if _get(cfg, f"exploration.{name}_end") > _get(cfg, f"exploration.{name}_init"):
            fail(f"exploration.{name}_end", f"<= exploration.{name}_init (it only decays)")


def _check_env_section(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """The env section is the class of its ``env.name`` (``env=doom``, not ``env.name=doom``
    on an Axes section)."""
    from omegaconf import DictConfig, OmegaConf

    env = _get(cfg, "env")
    kind = OmegaConf.get_type(env) if isinstance(env, DictConfig) else type(env)
    want = ENV_CONFIGS[_get(cfg, "env.name")]
    if is_dataclass(kind) and kind is not want:
        section = next((n for n, c in ENV_CONFIGS.items() if c is kind), None)
        fail(
            "env.name",
            f"{section!r} (the section is an {kind.__name__}; pick another env with its "
            f"section: env={_get(cfg, 'env.name')} on the command line, {want.__name__} in "
            "Python)",
        )


def _check_env_fields(cfg: Any, fail: Callable[[str, str], None], env_name: str) -> None:
    """Model and buffer fields that belong to another env."""
    for path, spec in _settings(TrainConfig).items():
        if path.startswith("env."):
            continue  # a section holds only its env's fields
        if spec.only_env not in (None, env_name) and _get(cfg, path) != spec.default:
            fail(path, f"{spec.default!r} unless env.name is {spec.only_env!r}")


def _check_loss_fields(cfg: Any, fail: Callable[[str, str], None], env_name: str) -> None:
    """The loss options that need each other (update scheme, n-step windows)."""
    if _get(cfg, "loss.td_trains_encoder") and _get(cfg, "optim.update_scheme") != "joint":
        fail(  # the alternating "successor" step holds no encoder parameter
            "loss.td_trains_encoder", "false unless optim.update_scheme is 'joint'"
        )
    if _get(cfg, "loss.q_td_weight") > 0 and _get(cfg, "optim.update_scheme") != "joint":
        fail(  # loss_q belongs to neither alternating group
            "loss.q_td_weight",
            "0 unless optim.update_scheme is 'joint' (train.py: loss=paper sets it to 0)",
        )
    if _get(cfg, "loss.sf_td_weight") == 0 and _get(cfg, "loss.q_td_weight") == 0:
        fail(  # nothing would train the psi / Lambda heads
            "loss.sf_td_weight", "> 0 unless loss.q_td_weight > 0 (loss_q then trains the heads)"
        )
    if _get(cfg, "loss.n_steps") > 1:
        if _get(cfg, "loss.q_td_weight") == 0 and not _get(cfg, "loss.sf_n_step"):
            fail(
                "loss.n_steps",
                "1 unless loss.q_td_weight > 0 or loss.sf_n_step (nothing else uses n-step "
                "returns)",
            )
        if _get(cfg, "loss.terminal") != "stop":
            fail("loss.n_steps", "1 unless loss.terminal is 'stop'")
    if _get(cfg, "loss.sf_n_step"):
        if _get(cfg, "loss.n_steps") == 1:
            fail("loss.sf_n_step", "false unless loss.n_steps > 1 (the window's length)")
        if env_name == "doom" and not _get(cfg, "buffer.frame_once"):
            fail(  # NStepReturns(path=True) holds n_steps stacks per transition
                "loss.sf_n_step",
                "false on Doom unless buffer.frame_once=true (the window's stacks are then "
                "frame ids of frames stored once, not n_steps stacks per transition)",
            )


def _check_budget(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """Batch, frames and env counts that must divide or bound each other."""
    if _get(cfg, "optim.batch_size") > _get(cfg, "buffer.size"):
        fail("optim.batch_size", f"<= buffer.size ({_get(cfg, 'buffer.size')})")
    per_batch, warmup = (
        _get(cfg, "collector.frames_per_batch"),
        _get(cfg, "collector.init_random_frames"),
    )
    if -(-_get(cfg, "collector.total_frames") // per_batch) * per_batch < warmup:
        fail(  # the frames of the last batch, whole batches counted, stay below the warmup
            "collector.total_frames",
            f">= collector.init_random_frames ({warmup}): the run would end before its "
            "first update",
        )
    if _get(cfg, "collector.frames_per_batch") % _get(cfg, "env.num_envs"):
        fail(
            "collector.frames_per_batch",
            f"a multiple of env.num_envs ({_get(cfg, 'env.num_envs')})",
        )


def _check_doom_runs(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """How the Doom games run, the doors, the spawn curriculum."""
    if _get(cfg, "env.threads") > _get(cfg, "env.num_envs"):
        fail("env.threads", f"<= env.num_envs ({_get(cfg, 'env.num_envs')}; 0: one per game)")
    if _get(cfg, "env.door_mode") != "raise":  # only on a scenario that has doors to change
        from torchrl_sosf.envs.doom.scenario import SCENARIOS  # the built-in maps, no engine

        takes = [name for name, s in SCENARIOS.items() if "door_mode" in s.options]
        if _get(cfg, "env.scenario") not in takes:
            fail(
                "env.door_mode",
                f"'raise' unless env.scenario is {' or '.join(map(repr, takes))} (the "
                "generated map)",
            )
    if _get(cfg, "env.goal_distance_start") is None:
        if _get(cfg, "env.goal_distance_frames") != 0:
            fail("env.goal_distance_frames", "0 unless env.goal_distance_start is set")
    else:
        if _get(cfg, "env.goal_distance_frames") < 1:
            fail("env.goal_distance_frames", ">= 1 with env.goal_distance_start (the curriculum)")
        if _get(cfg, "env.goal_distance_start") < _get(cfg, "env.min_goal_distance"):
            fail("env.goal_distance_start", ">= env.min_goal_distance")
        if _get(cfg, "collector.backend") != "single" or _get(cfg, "env.parallel"):
            fail(
                "env.goal_distance_start",
                "null with collector.backend != 'single' or env.parallel=true (the "
                "curriculum sets the training env in this process)",
            )


def _check_collector(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """The collector backend and its workers."""
    backend = _get(cfg, "collector.backend")
    workers = _get(cfg, "collector.num_workers")
    if backend != "single":
        if _get(cfg, "env.num_envs") % workers:
            fail(
                "env.num_envs",
                f"a multiple of collector.num_workers ({workers}) with backend={backend}",
            )
        if _get(cfg, "collector.frames_per_batch") % workers:
            fail("collector.frames_per_batch", f"a multiple of collector.num_workers ({workers})")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            fail(
                "collector.backend",
                "'single', 'multi_sync' or 'multi_async' where ray is not installed "
                "(pip install 'torchrl-sosf[ray]')",
            )


def _check_doom_env(cfg: Any, fail: Callable[[str, str], None]) -> None:
    """What ``DoomEnv`` would refuse once the run has started, checked here: the scenario
    file (a WAD, with ``env.map_name`` in it), the goal's game variable, the spawn modes
    a ``.wad`` allows. Reads the WAD's header and lump directory; starts no engine."""
    from torchrl_sosf.envs.doom.scenario import SCENARIOS  # the built-in maps, no engine

    scenario, map_name = _get(cfg, "env.scenario"), _get(cfg, "env.map_name")
    generated = scenario in SCENARIOS
    builtin = ", ".join(map(repr, SCENARIOS))  # 'four_rooms'
    pattern = r"MAP\d\d" if generated else r"MAP\d\d|E\dM\d"  # as DoomEnv reads it
    if not isinstance(map_name, str) or not re.fullmatch(pattern, map_name.upper()):
        fail("env.map_name", "like 'MAP01'" + ("" if generated else " or 'E1M1'"))
    goal = _get(cfg, "env.goal")
    if goal.startswith("variable:"):
        try:
            import vizdoom
        except ImportError:  # make_env raises the doom extra's install hint
            vizdoom = None
        if vizdoom is not None:
            names = sorted(n for n in dir(vizdoom.GameVariable) if n.isupper())
            name = goal[len("variable:") :].upper()
            if name not in names:
                close = ", ".join(f"variable:{n}" for n in difflib.get_close_matches(name, names))
                hint = f"did you mean {close}?" if close else "e.g. variable:AMMO2, variable:HEALTH"
                fail(
                    "env.goal",
                    f"'exit', 'item' or 'variable:NAME' with NAME a ViZDoom GameVariable ({hint})",
                )
    if _get(cfg, "env.goal_reward") == "delta" and goal == "exit":
        fail(
            "env.goal_reward",
            "'fixed' with env.goal=exit (delta pays the change of the goal's variable: "
            "env.goal=item or variable:NAME)",
        )
    regions = generated or _get(cfg, "env.spawn_regions") is not None
    goal_spawn = _get(cfg, "env.goal_spawn") or ("random" if generated else "map")
    for name in ("agent_spawn", "goal_spawn"):
        if _get(cfg, f"env.{name}") == "random" and not regions:
            fail(
                f"env.{name}",
                "'map' or null for a .wad scenario without env.spawn_regions (random spawns "
                "are drawn from them: env.spawn_regions=[[x0,y0,x1,y1],...] in map units)",
            )
    if _get(cfg, "env.remove_map_pickups") and goal_spawn != "random":
        fail("env.remove_map_pickups", "false unless env.goal_spawn is 'random' (a summoned goal)")
    if _get(cfg, "env.goal_distance_metric") == "path" and not generated:
        fail(
            "env.goal_distance_metric",
            f"'euclidean' unless env.scenario is {' or '.join(map(repr, SCENARIOS))} (path "
            "walks through its doors)",
        )
    if generated:
        return
    path = Path(str(scenario)).expanduser()
    if path.suffix.lower() != ".wad" or not path.is_file():
        why = "not a .wad file name" if path.suffix.lower() != ".wad" else "no such file"
        fail("env.scenario", f"{builtin} or the path of an existing .wad file ({why})")
    from torchrl_sosf.envs.doom.wad import read_wad  # the header and directory, no engine

    try:
        info = read_wad(path)
    except ValueError as err:  # "<path>: scenario is not a WAD file (...)"
        raise ConfigError(
            f"env.scenario must be {builtin} or the path of a WAD file, got {scenario!r}: "
            f"{str(err).removeprefix(f'{path}: ')}"
        ) from None
    if map_name.upper() not in info.maps:
        fail("env.map_name", f"a map of {scenario} (its maps: {', '.join(info.maps) or 'none'})")


def flatten_config(d: dict, prefix: str = "") -> dict[str, Any]:
    """A nested config dict as ``{"dotted.key": value}`` (the keys ``OmegaConf.update`` takes).

    Examples:
        >>> flatten_config({"env": {"name": "reacher", "num_envs": 16}, "seed": 0})
        {'env.name': 'reacher', 'env.num_envs': 16, 'seed': 0}
    """
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten_config(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_resumable(saved_config: dict, cfg: Any, where: Any) -> None:
    """Refuses to resume a run whose config differs from the checkpoint's.

    Only the fields declared ``resumable`` (run control: ``resume``, ``progress*``,
    ``output_dir``, ``collector.total_frames`` / ``backend`` / ``num_workers`` /
    ``ray_address``, ``checkpoint_interval_frames``, ``checkpoint_buffer``, ``on_nonfinite``,
    ``env.max_restarts`` / ``step_timeout``, ``logger.*``, ``device``) may change.

    Args:
        saved_config: the checkpoint's config, as :func:`as_dict` wrote it.
        cfg: the :class:`TrainConfig` of the resumed run.
        where: the run directory, for the message.

    Raises:
        ConfigError: naming the first field that differs, with both values.

    Examples:
        >>> saved = as_dict(TrainConfig())
        >>> more = TrainConfig()
        >>> more.collector.total_frames = 600_000  # run control: may grow
        >>> check_resumable(saved, more, "runs/a")
        >>> other = TrainConfig(seed=1)
        >>> check_resumable(saved, other, "runs/a")
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: resume: seed is 1 but the checkpoint in
        runs/a was written with seed=0; use the same value, or another output_dir for a new run
    """
    specs = _settings(TrainConfig)
    resumable = {path for path, spec in specs.items() if spec.resumable}
    new = flatten_config(as_dict(cfg))
    # a config written before the env sections lists every env's fields
    old = flatten_config({**saved_config, "env": own_env_fields(saved_config.get("env", {}))})
    for key in sorted(set(new) | set(old)):
        if key not in old and key in specs and new.get(key) == specs[key].default:
            continue  # a field added since the checkpoint was written, at its default
        if key not in resumable and old.get(key) != new.get(key):
            raise ConfigError(
                f"resume: {key} is {new.get(key)!r} but the checkpoint in {where} was written "
                f"with {key}={old.get(key)!r}; use the same value, or another output_dir for a new run"
            )


def as_dict(cfg: Any) -> dict:
    """Plain nested dict of a dataclass config (for saving next to the results).

    Examples:
        >>> as_dict(LossConfig())
        {'gamma': 0.99, 'loss_function': 'l2', 'terminal': 'stop', 'td_trains_encoder': False,
         'q_td_weight': 0.0, 'double_q': False, 'n_steps': 1, 'sf_n_step': False,
         'lagged_reward': False, 'reward_scale': 1.0, 'reconstruction_weight': 1.0,
         'reward_weight': 1.0, 'sf_td_weight': 1.0, 'reconstruction_batch': 0}
        >>> d = as_dict(TrainConfig())
        >>> d["env"]["num_envs"], d["optim"]["lr"]
        (64, 0.001)
    """
    if is_dataclass(cfg):
        return {f.name: as_dict(getattr(cfg, f.name)) for f in fields(cfg)}
    return cfg


def register_loss_setups() -> None:
    """Registers :data:`LOSS_SETUPS` with Hydra's ConfigStore as the ``loss`` group
    (``loss=sf_dqn`` / ``loss=paper`` in ``examples/train.py``, whose defaults pick one).

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_loss_setups()
        >>> sorted(ConfigStore.instance().list("loss"))
        ['paper.yaml', 'sf_dqn.yaml']
    """
    from hydra.core.config_store import ConfigStore

    for name in LOSS_SETUPS:
        ConfigStore.instance().store(
            group="loss", name=name, node=loss_setup(name), package="_global_"
        )


def register_configs() -> None:
    """Registers :class:`TrainConfig` with Hydra's ConfigStore as ``train_schema``, and
    each env's section as ``env/<name>_schema`` (an env group file starts from it:
    ``defaults: [doom_schema, _self_]``).

    The schema's env section is the common :class:`EnvConfig`; the env group turns it
    into the env's own class, so a run's config lists that env's fields only.

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_configs()
        >>> "train_schema.yaml" in ConfigStore.instance().list("")
        True
        >>> sorted(ConfigStore.instance().list("env"))
        ['axes_schema.yaml', 'doom_schema.yaml', 'reacher_schema.yaml']
    """
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig(env=EnvConfig()))
    cs.store(group="model", name="model_schema", node=ModelConfig)
    for name, cls in ENV_CONFIGS.items():
        cs.store(group="env", name=f"{name}_schema", node=cls)
