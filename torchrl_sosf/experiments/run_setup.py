"""A run's set-up, in one pass: the finished, validated config and the run folder.

:func:`prepare_run` is everything :func:`~torchrl_sosf.experiments.loop.run` does before
it builds a part:

1. :func:`to_config`: a :class:`~torchrl_sosf.experiments.config.TrainConfig` from the
   script's config (a dataclass, an OmegaConf config or a dict);
2. a transfer run (``mode=transfer``) reads its training checkpoint and takes the
   architecture (``model``) and the observation (``env.variant``, ``env.observation``)
   from it, whatever the command line says;
3. :func:`~torchrl_sosf.experiments.config.validate`, once, on the finished config;
4. the run folder (:func:`output_folder`): a new run never writes into a folder that
   holds another run (``checkpoint.pt`` or ``metrics.csv``); ``resume=true`` needs a
   checkpoint to continue (without ``output_dir``: the latest run of the same config
   under ``runs/``, :func:`latest_run`), which is loaded and checked against the config.

Nothing changes the config after step 3. The :class:`RunSetup` it returns holds the
config with the folder and the checkpoints the run starts from; the loop only builds
the parts from it and trains.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from omegaconf import OmegaConf

from torchrl_sosf.experiments.checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_run_checkpoint,
)
from torchrl_sosf.experiments.config import (
    AxesEnvConfig,
    ConfigError,
    EnvConfig,
    ModelConfig,
    TrainConfig,
    check_resumable,
    env_config,
    env_section,
    own_env_fields,
    validate,
)
from torchrl_sosf.experiments.guards import RUN_FILES, display_path, holds_run, is_new_folder, say

__all__ = [
    "RunSetup",
    "prepare_run",
    "to_config",
    "output_folder",
    "latest_run",
    "default_folder_name",
    "apply_transfer_source",
]


@dataclass(frozen=True)
class RunSetup:
    """A run ready to be built: its finished config, its folder, what it starts from.

    ``cfg`` is validated and final (a transfer run's ``model`` and observation fields are
    its checkpoint's); ``is_new``: the folder was missing or empty (the run removes it
    again if it never starts); ``saved``: the checkpoint a ``resume`` run continues
    (``None``: a new run); ``trained``: a transfer run's training checkpoint (``None``:
    training). :func:`prepare_run` makes one.

    Examples:
        >>> setup = RunSetup(TrainConfig(), Path("runs/a"), is_new=True)
        >>> setup.start_frames, setup.frames_left, setup.saved is None, setup.trained is None
        (0, 300000, True, True)
        >>> RunSetup(TrainConfig(), Path("runs/a"), False, saved={"frames": 4096}).start_frames
        4096
    """

    cfg: TrainConfig
    output_dir: Path
    is_new: bool
    saved: dict[str, Any] | None = None
    trained: dict[str, Any] | None = None
    #: the frames already collected: the resumed checkpoint's, else 0
    start_frames: int = field(init=False)
    #: the frames still to collect (0 or less: a finished run resumed, nothing to train)
    frames_left: int = field(init=False)

    def __post_init__(self) -> None:
        start = self.saved["frames"] if self.saved is not None else 0
        object.__setattr__(self, "start_frames", start)
        object.__setattr__(self, "frames_left", self.cfg.collector.total_frames - start)


def to_config(cfg: Any) -> TrainConfig:
    """A :class:`TrainConfig` from a ``TrainConfig``, an OmegaConf config or a plain dict
    (e.g. a checkpoint's ``"config"``), merged over the defaults; its env section is the
    class of its ``env.name`` (:func:`~torchrl_sosf.experiments.config.own_env_fields`
    upgrades a config that lists every env's fields).

    Examples:
        >>> cfg = to_config({"seed": 3, "env": {"variant": "easy"}})
        >>> type(cfg).__name__, cfg.seed, cfg.env.variant, cfg.env.name
        ('TrainConfig', 3, 'easy', 'axes')
        >>> type(to_config({"env": {"name": "doom", "door_mode": "none"}}).env).__name__
        'DoomEnvConfig'
        >>> to_config(cfg) is cfg
        True
    """
    if isinstance(cfg, TrainConfig):
        if type(cfg.env) is EnvConfig:  # the common fields only: its env's class
            cfg.env = env_section(cfg.env)
        return cfg
    tree: dict[str, Any] = (
        cast(dict, OmegaConf.to_container(cfg, resolve=True))
        if OmegaConf.is_config(cfg)
        else dict(cfg)
    )
    env = dict(tree.get("env") or {})
    tree["env"] = own_env_fields(env)  # a config written before the env sections: upgraded
    schema = TrainConfig(env=env_config(env.get("name", "axes")))
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), tree))


def prepare_run(cfg: TrainConfig | Any) -> RunSetup:
    """The set-up of a run (the steps in this module's docstring), before any part is built.

    A ``TrainConfig`` is finished in place (a transfer run takes its checkpoint's
    ``model``, ``env.variant`` and ``env.observation``) and is ``setup.cfg``.

    Raises:
        ConfigError: a bad field (:func:`~torchrl_sosf.experiments.config.validate`), a
            transfer checkpoint of another env, a folder that holds another run, or a
            ``resume`` with nothing to resume.
        CheckpointError: ``transfer.checkpoint`` is no training checkpoint.

    Examples:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> setup = prepare_run({"output_dir": str(folder), "env": {"variant": "easy"}})
        >>> setup.output_dir == folder, setup.is_new, setup.cfg.env.variant, setup.saved
        (True, True, 'easy', None)
        >>> prepare_run({"output_dir": str(folder), "resume": True})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: resume: no checkpoint in ...: nothing to
        resume (is output_dir right?); drop resume=true to start a new run there
    """
    cfg = to_config(cfg)
    trained = apply_transfer_source(cfg)  # the checkpoint's model and env fields, first
    validate(cfg)  # the finished config; nothing changes it from here on
    output_dir = output_folder(cfg, default=lambda: _default_output_dir(cfg))
    saved = _saved_run(cfg, output_dir)  # resume: the checkpoint to continue (None: new run)
    return RunSetup(cfg, output_dir, is_new_folder(output_dir), saved=saved, trained=trained)


def default_folder_name(cfg: TrainConfig) -> str:
    """``<time>_<mode>_<env>-<variant>_<model>_seed<seed>``, the name of a default run folder.

    Examples:
        >>> default_folder_name(TrainConfig())  # doctest: +ELLIPSIS
        '..._train_axes-hard_second_order_seed0'
    """
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return f"{stamp}_{cfg.mode}_{cfg.env.name}-{cfg.env.variant}_{cfg.model.name}_seed{cfg.seed}"


def _saved_config(folder: Path) -> dict | None:
    try:
        loaded = OmegaConf.to_container(OmegaConf.load(folder / "config.yaml"))
    except Exception:  # noqa: BLE001 - any unreadable config: not a run to continue
        return None
    return loaded if isinstance(loaded, dict) else None


def latest_run(cfg: TrainConfig, root: str | Path) -> Path:
    """The run folder under ``root`` with a checkpoint of ``cfg``'s experiment (every
    field but the run-control ones equal), most recently checkpointed first.

    Raises:
        ConfigError: when there is none, with the command-line ways out.

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> latest_run(TrainConfig(), root)  # doctest: +ELLIPSIS +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: resume: no run of this config under ...
    """
    root = Path(root)
    found, others = [], 0
    for folder in sorted(root.iterdir()) if root.is_dir() else ():
        if not (folder / "checkpoint.pt").is_file():
            continue
        saved = _saved_config(folder)
        try:
            if saved is None:
                raise ConfigError("no config.yaml")
            check_resumable(saved, cfg, folder)
        except ConfigError:
            others += 1
            continue
        found.append(folder)
    if not found:
        raise ConfigError(
            f"resume: no run of this config under {display_path(root)} to continue ({others} "
            "checkpointed run(s) there have other settings); pass output_dir=<run folder> "
            "with resume=true, or drop resume=true to start a new run"
        )
    return max(found, key=lambda f: (f / "checkpoint.pt").stat().st_mtime_ns)


def output_folder(cfg: TrainConfig, default: Callable[[], Path]) -> Path:
    """The folder a run writes to; refuses the folder of another run.

    ``cfg.output_dir`` if set; else, with ``resume``, the latest run of the same config
    next to where ``default()`` would put a new one (:func:`latest_run`); else
    ``default()``.

    Raises:
        ConfigError: a new run (no ``resume``) in a folder that holds a run, or a
            ``resume`` with no checkpoint to continue.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> cfg = TrainConfig(output_dir=str(d))
        >>> output_folder(cfg, default=lambda: Path("unused")) == d
        True
        >>> _ = (d / "metrics.csv").write_text("frames\\n")
        >>> output_folder(cfg, default=lambda: Path("unused"))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: output_dir: ... holds another run ...
        >>> cfg.resume = True
        >>> output_folder(cfg, default=lambda: Path("unused"))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: resume: ... holds a run that stopped ...
    """
    if cfg.output_dir:
        out = Path(cfg.output_dir)
    elif cfg.resume:
        out = latest_run(cfg, default().parent)
        say(f"[torchrl-sosf] resume: continuing {display_path(out)}, the latest run of this config")
    else:
        out = default()
    shown = display_path(out)
    if cfg.resume and not (out / "checkpoint.pt").is_file():
        if holds_run(out):
            raise ConfigError(
                f"resume: {shown} holds a run that stopped before its first checkpoint: "
                "nothing to resume; start a new run with another output_dir"
            )
        raise ConfigError(
            f"resume: no checkpoint in {shown}: nothing to resume (is output_dir right?); "
            "drop resume=true to start a new run there"
        )
    if not cfg.resume and holds_run(out):
        files = ", ".join(name for name in RUN_FILES if (out / name).is_file())
        raise ConfigError(
            f"output_dir: {shown} holds another run ({files}); add resume=true to continue "
            "it, or pass a new output_dir for a new run (nothing was changed)"
        )
    return out


def _default_output_dir(cfg: TrainConfig) -> Path:
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except (ImportError, ValueError):
        out = Path("runs") / default_folder_name(cfg)
        for n in range(2, 1000):  # two runs started in the same second: a new folder each
            if not out.exists():
                break
            out = out.with_name(f"{default_folder_name(cfg)}-{n}")
        return out


def apply_transfer_source(cfg: TrainConfig) -> dict[str, Any] | None:
    """The trained checkpoint of a transfer run (``None`` for training); its architecture
    and observation replace the config's, whatever the CLI says. Without
    ``transfer.checkpoint``, ``None``: :func:`validate` then names the missing field.

    Examples:
        >>> apply_transfer_source(TrainConfig()) is None  # a training run
        True
        >>> apply_transfer_source(TrainConfig(mode="transfer")) is None  # validate names it
        True
    """
    if cfg.mode != "transfer" or not cfg.transfer.checkpoint:
        return None
    trained = load_checkpoint(cfg.transfer.checkpoint)
    config = trained.get("config")
    if not (isinstance(config, dict) and "model" in trained and "model" in config):
        raise CheckpointError(
            f"transfer.checkpoint: {cfg.transfer.checkpoint!r} is not a torchrl-sosf training "
            f"checkpoint (it holds {sorted(map(str, trained))}, not 'config' and 'model')"
        )
    if config["env"]["name"] != cfg.env.name:
        raise ConfigError(
            f"transfer.checkpoint: {cfg.transfer.checkpoint!r} was trained on env "
            f"{config['env']['name']!r}, this run's env.name is {cfg.env.name!r}: pass "
            f"env={config['env']['name']} (transfer keeps the training env)"
        )
    cfg.model = ModelConfig(**config["model"])
    cfg.env.variant = config["env"]["variant"]
    if isinstance(cfg.env, AxesEnvConfig):  # the model's input layout (older: contextual)
        cfg.env.observation = config["env"].get("observation", "contextual")
    return trained


def _saved_run(cfg: TrainConfig, output_dir: Path) -> dict[str, Any] | None:
    """The checkpoint a ``resume`` run continues from (``None``: start a new run), checked
    against the config and upgraded to the current layout."""
    if not cfg.resume:
        return None
    saved = load_run_checkpoint(output_dir)  # state only; the buffer is restored later
    if saved is None:  # output_folder checked it exists: removed since
        raise ConfigError(f"resume: no checkpoint in {output_dir}: nothing to resume")
    if "resume" not in saved:
        raise ConfigError(
            f"resume: {output_dir / 'checkpoint.pt'} holds no resume state (written by an "
            "older version?); use another output_dir"
        )
    check_resumable(saved["config"], cfg, output_dir)
    # checkpoints written before RunCheckpoint kept the counters at the top level and the
    # RNG and collector states inside "resume"
    r = saved["resume"]
    r.setdefault("frames", saved["frames"])
    r.setdefault("updates", saved["updates"])
    saved.setdefault("rng", {k: r.get(k) for k in ("torch_rng", "env_rng", "eval_env_rng")})
    saved.setdefault("collector", {"carrier": r.get("carrier"), "traj_pool": r.get("traj_pool")})
    return saved
