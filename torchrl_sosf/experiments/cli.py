"""What the example scripts share: run a config, report user errors in one paragraph."""

from __future__ import annotations

import difflib
import shlex
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from torchrl_sosf.experiments.checkpoint import CheckpointError, DiskSpaceError
from torchrl_sosf.experiments.config import ENV_CONFIGS, ConfigError, TrainConfig, settings
from torchrl_sosf.experiments.guards import RunInterrupted, RunLog, display_path, say
from torchrl_sosf.experiments.loop import NonFiniteError, run, to_config

__all__ = [
    "run_from_cli",
    "result_lines",
    "table_from_cli",
    "check_overrides",
    "check_cli_config",
    "resume_command",
    "compose_config",
    "config_groups_help",
]

# user errors: one `error: ...` line, exit status 2
_USER_ERRORS = (ConfigError, FileNotFoundError, CheckpointError, DiskSpaceError)


def _hydra() -> Any:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get()
    except (ImportError, ValueError):  # not inside a @hydra.main
        return None


def _leaves(node: Any, prefix: str = "") -> list[str]:
    out = []
    for key, value in node.items():
        if isinstance(value, dict):
            out += _leaves(value, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}")
    return out


def _unknown_key(
    path: str, known: list[str], added: bool = True, groups: tuple[str, ...] = ()
) -> str:
    section, _, _ = path.rpartition(".")
    siblings = sorted(k for k in known if k.rpartition(".")[0] == section) or sorted(
        {k.split(".")[0] for k in known}
    )
    # cutoff 0.7: 'scenarioo' -> 'scenario', 'lrr' -> 'lr', but no 'resume' for 'preset'
    close = difflib.get_close_matches(path, [*known, *(() if section else groups)], 1, 0.7)
    hint = f": did you mean {close[0]}?" if close else ""
    where = f"the keys of {section}" if section else "the top-level keys"
    listing = f"{where}: {', '.join(siblings)}"
    if groups and not section:
        listing += f"; the config groups: {', '.join(groups)}"
    return f"unknown key {path!r}{' (added with +)' if added else ''}{hint} ({listing})"


def _error(problem: str) -> NoReturn:
    print(f"error: {problem}", file=sys.stderr)
    sys.exit(2)


def _group_options(config_dir: Path, group: str) -> list[str]:
    """The options of a config group: the YAML files of its folder and the ConfigStore's
    nodes (schema nodes, ``*_schema``, left out: they are the bare defaults)."""
    from hydra.core.config_store import ConfigStore

    names = {p.stem for p in (config_dir / group).glob("*.yaml")}
    try:
        names |= {n.removesuffix(".yaml") for n in ConfigStore.instance().list(group)}
    except OSError:  # not a ConfigStore group
        pass
    return sorted(n for n in names if not n.endswith("_schema"))


def _defaults_list(config_dir: Path, config_name: str | None) -> list[Any] | None:
    """The defaults list of ``config_dir/<config_name>.yaml`` (``None``: no such file)."""
    from omegaconf import OmegaConf

    primary = config_dir / f"{config_name}.yaml"
    if config_name is None or not primary.is_file():
        return None
    return list(OmegaConf.load(primary).get("defaults", []))


def _config_groups(config_dir: Path, config_name: str | None = None) -> tuple[str, ...]:
    """The config groups a script's overrides may choose (``env=doom``, ``preset=cpu``): the
    ConfigStore's and the folders of ``config_dir``; of the folders only those the defaults
    list of ``config_dir/<config_name>.yaml`` picks when there is that file (the ``preset``
    folder is ``train_doom.yaml``'s, not ``train.yaml``'s)."""
    from hydra.core.config_store import ConfigStore

    stored = {n for n in ConfigStore.instance().list("") if not n.endswith(".yaml")}
    folders = {p.name for p in config_dir.iterdir() if p.is_dir()} if config_dir.is_dir() else set()
    entries = _defaults_list(config_dir, config_name)
    if entries is not None:
        # {"env": "doom"}, {"override hydra/job_logging": "none"}, {"x@pkg": ...}
        picked = {
            str(key).split()[-1].split("@")[0]
            for entry in entries
            if not isinstance(entry, str)
            for key in entry
        }
        folders &= picked
    return tuple(sorted((stored | folders) - {"hydra"}))


def _selected_env(config_dir: Path, script: str | None, overrides: list[Any]) -> str:
    """The env whose section a command line composes: its ``env=NAME``, else the ``env``
    entry of the script's defaults list (``<script name>.yaml``), else Axes; an env
    option that is no env name is read for its ``name``."""
    from omegaconf import OmegaConf

    option = next(
        (o.value() for o in overrides if o.key_or_group == "env" and not o.is_sweep_override()),
        None,
    )
    if option is None:
        for entry in _defaults_list(config_dir, Path(script).stem if script else None) or []:
            if not isinstance(entry, str) and "env" in entry:
                option = entry["env"]
    if option in ENV_CONFIGS or option is None:
        return option or "axes"
    file = config_dir / "env" / f"{option}.yaml"
    loaded: Any = OmegaConf.load(file) if file.is_file() else {}
    name = (loaded.get("env") or {}).get("name") if "env" in loaded else loaded.get("name")
    return name if name in ENV_CONFIGS else "axes"


def config_groups_help(config_dir: str | Path, config_name: str) -> str:
    """The "Configuration groups" lines of a script's ``--help``: the groups its defaults
    list picks (``train.py`` has no ``preset``, ``train_doom.py`` has one) and their
    options, without the schema nodes (``env/doom_schema`` is what ``env=doom`` starts
    from, not an option). The scripts' help templates read it through the
    ``sosf_config_groups`` resolver.

    Examples:
        >>> print(config_groups_help("examples/configs", "train_doom"))  # doctest: +ELLIPSIS
        env: axes, doom, reacher
        loss: paper, sf_dqn
        model: doom_cpu_linear, ...
        preset: cpu, paper
    """
    config_dir = Path(config_dir)
    lines = []
    for group in _config_groups(config_dir, config_name):
        options = _group_options(config_dir, group)
        if options:
            lines.append(f"{group}: {', '.join(options)}")
    return "\n".join(lines)


def _config_groups_of_script(config_name: str) -> str:
    # the training scripts keep their configs in configs/ beside them (examples/)
    return config_groups_help(Path(sys.argv[0]).resolve().parent / "configs", config_name)


def _register_help_resolver() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("sosf_config_groups"):
        OmegaConf.register_new_resolver("sosf_config_groups", _config_groups_of_script)


_register_help_resolver()


def _schema_keys(node: Any, prefix: str = "") -> list[str]:
    out = []
    for key, value in node.items():
        if isinstance(value, dict) and value:
            out += _schema_keys(value, f"{prefix}{key}.")
        else:  # a leaf, or a free-form dict field (``overrides``)
            out.append(f"{prefix}{key}")
    return out


def check_overrides(schema: type, config_dir: str | Path, argv: list[str] | None = None) -> None:
    """Refuses, as one ``error: ...`` line and exit status 2, a command-line override that
    Hydra would refuse with a multi-line message: call it before the ``@hydra.main``.

    * ``key=value`` where ``key`` is no field of ``schema`` (a typo: the line says
      which field was meant and lists the section's keys, where Hydra advises ``+key``,
      which :func:`check_cli_config` then refuses);
    * a value of the wrong type (``collector.num_workers=two``): the line says what the
      field accepts;
    * ``group=option`` where the group has no such option (``model=lineer``), or a group
      that is not this script's: the folder's groups are those the defaults list of
      ``<script name>.yaml`` in ``config_dir`` picks, where there is that file
      (``train.py preset=cpu``: ``preset`` is ``train_doom.yaml``'s).

    Keys added with ``+`` / ``++`` are left to :func:`check_cli_config`, Hydra's own keys
    (``hydra.*``, ``hydra/...``) and sweeps to Hydra; with a flag (``--help``, ``-m``,
    ``--cfg``) nothing is checked. ``argv``: the command line (``sys.argv`` when ``None``).

    Examples:
        >>> import contextlib
        >>> from torchrl_sosf.experiments.config import TrainConfig
        >>> check_overrides(TrainConfig, "examples/configs", ["train.py", "env.variant=easy"])
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     try:
        ...         check_overrides(TrainConfig, "examples/configs", ["train_doom.py", "env.scenari=x"])
        ...     except SystemExit as exit:
        ...         print("exit status", exit.code)  # doctest: +ELLIPSIS
        error: unknown key 'env.scenari': did you mean env.scenario? (the keys of env: ...)
        exit status 2
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

    args = list(sys.argv if argv is None else argv)[1:]
    if any(a.startswith("-") for a in args):
        return  # --help, --cfg, -m ...: Hydra's own modes
    try:
        overrides = OverridesParser.create().parse_overrides(args)
    except HydraException as err:  # a syntax error: Hydra's message, on one line
        _error(" ".join(str(err).split()))
    config_dir = Path(config_dir)
    script = list(sys.argv if argv is None else argv)[:1]
    groups = _config_groups(config_dir, Path(script[0]).stem if script else None)
    specs = settings(TrainConfig) if schema is TrainConfig else {}
    env_name = None
    if schema is TrainConfig:  # the env section the command line picks: its fields only
        env_name = _selected_env(config_dir, script[0] if script else None, overrides)
        node = OmegaConf.structured(TrainConfig(env=ENV_CONFIGS[env_name]()))
    else:
        node = OmegaConf.structured(schema)
    known = _schema_keys(OmegaConf.to_container(node))
    for override in overrides:
        key = override.key_or_group
        if (
            override.is_add()
            or override.is_force_add()
            or override.is_delete()
            or override.is_sweep_override()
            or override.package is not None
            or key == "hydra"
            or key.startswith(("hydra.", "hydra/"))
        ):
            continue
        value = override.value()
        if key in groups or "/" in key:
            options = _group_options(config_dir, key)
            if key in groups and isinstance(value, str) and options and value not in options:
                _error(f"{key}={value}: no such option of the group {key} ({', '.join(options)})")
            continue
        try:
            OmegaConf.update(node, key, value, merge=True)
        except (ConfigAttributeError, ConfigKeyError):
            owner = specs[key].only_env if key.startswith("env.") and key in specs else None
            if owner is not None:  # another env's option
                _error(
                    f"{key} is an option of env={owner}, not of this run's env={env_name} "
                    f"(choose the env with env={owner})"
                )
            _error(_unknown_key(key, known, added=False, groups=groups))
        except ValidationError as err:
            if key not in specs:  # another schema (ReproduceConfig): OmegaConf's first line
                _error(f"{key}: {str(err).splitlines()[0]}")
            _error(f"{key} must be {specs[key].describe()}, got {value!r}")


def check_cli_config(cfg: Any, model_choice: str | None = None) -> None:
    """Refuses, as one ``error: ...`` line and exit status 2, what the schema lets through.

    * a key that is no field (``+optim.lrr=5``, ``+foo=1``: Hydra's ``+`` adds any key,
      and the typed config then drops it);
    * a Doom model (``model=doom_*``, examples/configs/model/) on another env.

    ``model_choice`` is Hydra's choice of the ``model`` group (read from Hydra when
    ``None`` inside a ``@hydra.main``).

    Examples:
        >>> import contextlib
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"optim": {"lr": 1e-3, "lrr": 5}})
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     try:
        ...         check_cli_config(cfg)
        ...     except SystemExit as exit:
        ...         print("exit status", exit.code)  # doctest: +ELLIPSIS
        error: unknown key 'optim.lrr' (added with +): did you mean optim.lr? (the keys of optim: ...)
        exit status 2
    """
    from omegaconf import DictConfig, OmegaConf

    known = list(settings())
    problem = None
    if isinstance(cfg, (DictConfig, dict)):
        tree = OmegaConf.to_container(cfg) if isinstance(cfg, DictConfig) else cfg
        for path in _leaves(tree):
            if path not in known and not any(k.startswith(f"{path}.") for k in known):
                problem = _unknown_key(path, known)
                break
    hydra = _hydra()
    if model_choice is None and hydra is not None:
        model_choice = hydra.runtime.choices.get("model")
    if isinstance(cfg, (DictConfig, dict)):
        env_name = (cfg.get("env") or {}).get("name", "axes")
    else:
        env_name = cfg.env.name
    if problem is None and model_choice and model_choice.startswith("doom_") and env_name != "doom":
        problem = (
            f"model={model_choice} is a Doom model (examples/configs/model/{model_choice}.yaml) "
            f"but env.name is {env_name!r}; use model=linear or model=second_order, or train "
            "on Doom with examples/train_doom.py"
        )
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)


def resume_command(output_dir: str | Path, argv: list[str] | None = None) -> str:
    """The command line that resumes the run in ``output_dir``: this one, with
    ``output_dir=... resume=true`` in place of any ``output_dir`` / ``resume``.

    Examples:
        >>> resume_command("runs/a", ["examples/train.py", "seed=2", "resume=false"])
        'python examples/train.py seed=2 output_dir=runs/a resume=true'
    """
    argv = list(sys.argv if argv is None else argv)
    kept = [a for a in argv[1:] if a.split("=", 1)[0].lstrip("+~") not in ("output_dir", "resume")]
    script = display_path(argv[0]) if argv and argv[0] else "examples/train.py"
    return shlex.join(
        ["python", script, *kept, f"output_dir={display_path(output_dir)}", "resume=true"]
    )


def compose_config(
    config_dir: str | Path, config_name: str, overrides: Sequence[str] = ()
) -> TrainConfig:
    """The resolved config a script's ``@hydra.main(config_path=config_dir,
    config_name=config_name)`` gets for the command-line ``overrides``, as a
    :class:`~torchrl_sosf.experiments.config.TrainConfig`: what a benchmark or a test
    builds from a script's preset (``examples/train_doom.py``'s ``preset=cpu``) without
    restating it.

    Composed with Hydra's compose API (the schema and the ``loss`` set-ups registered
    first), so it must be called outside a ``@hydra.main``.

    Examples:
        >>> cfg = compose_config("examples/configs", "train_doom", ["preset=cpu", "seed=3"])
        >>> cfg.env.name, cfg.model.feature_dim, cfg.env.num_envs, cfg.seed
        ('doom', 32, 4, 3)
        >>> compose_config("examples/configs", "train", ["model=linear"]).model.beta
        0.0
    """
    from hydra import compose, initialize_config_dir

    from torchrl_sosf.experiments.config import register_configs, register_loss_setups

    register_configs()
    register_loss_setups()
    with initialize_config_dir(str(Path(config_dir).resolve()), version_base="1.3"):
        return to_config(compose(config_name, overrides=list(overrides)))


def _remove_if_empty(folder: Path | None) -> None:
    """Hydra makes its run folder before the run starts: remove it if nothing went in."""
    if folder is not None and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


def _percent(rate: float) -> str:
    return "n/a" if rate != rate else f"{100 * rate:.1f} %"  # nan: no episode ended


def result_lines(result: Any, cfg: Any, label: str = "score", digits: int = 3) -> list[str]:
    """The lines that report a finished run: its score and goal-reached rate (training
    window and greedy evaluation), and where its files are.

    Examples:
        >>> from pathlib import Path
        >>> from torchrl_sosf.experiments.config import TrainConfig
        >>> from torchrl_sosf.experiments.loop import RunResult
        >>> cfg = TrainConfig()  # metric_window 1,000, 64 envs
        >>> result = RunResult(
        ...     output_dir=Path("runs/a"), score=-1.0564, eval_score=-0.9, frames=300_032,
        ...     num_parameters=2084, checkpoint=Path("runs/a/checkpoint.pt"),
        ...     metrics=Path("runs/a/metrics.csv"), goal_reached=0.4531, score_steps=1000,
        ... )
        >>> print("\\n".join(result_lines(result, cfg)))  # doctest: +NORMALIZE_WHITESPACE
        score: -1.056 mean reward per step over the last 1,000 steps (greedy eval: -0.900);
        goal reached: 45.3 % of the episodes that ended in the last 1,000 steps of each env
        (greedy eval: n/a); 2,084 parameters
        results written to runs/a (metrics.csv, summary.json, checkpoint.pt, config.yaml,
        train.log)
    """
    steps = result.score_steps or cfg.metric_window
    of_window = f"over the last {steps:,} steps"
    if steps < cfg.metric_window:  # a run shorter than its window
        of_window = f"over all {steps:,} steps of the run (metric_window={cfg.metric_window:,})"
    env_steps = min(cfg.metric_window, result.frames // max(cfg.env.num_envs, 1))
    return [
        f"{label}: {result.score:.{digits}f} mean reward per step {of_window} (greedy eval: "
        f"{result.eval_score:.{digits}f}); goal reached: {_percent(result.goal_reached)} of "
        f"the episodes that ended in the last {env_steps:,} steps of each env (greedy eval: "
        f"{_percent(result.eval_goal_reached)}); {result.num_parameters:,} parameters",
        f"results written to {display_path(result.output_dir)} (metrics.csv, summary.json, "
        "checkpoint.pt, config.yaml, train.log)",
    ]


def run_from_cli(cfg: Any, label: str = "score", digits: int = 3) -> float:
    """Runs ``cfg`` and prints its score, goal-reached rate and output folder (also
    into the run's ``train.log``).

    A bad config value, a key added with ``+`` that is no field, a missing or
    unreadable checkpoint, a folder that holds another run or too little disk space is
    a user error: it is printed as one ``error: ...`` line naming the field or file, and
    the process exits with status 2 instead of showing a traceback. A run stopped by a
    non-finite loss, gradient or parameter (``on_nonfinite=stop``) prints which one and
    exits with status 3; its last good checkpoint is left as it was. ``SIGINT``
    (Ctrl-C) or ``SIGTERM`` writes a final checkpoint, prints it and the command that
    resumes it, and exits with status 130 / 143. Hydra's run folder is removed when the
    run wrote nothing into it.

    Examples:
        A bad value ends the process with one line on stderr (shown here on stdout):

        >>> import contextlib
        >>> from torchrl_sosf.experiments.config import TrainConfig
        >>> cfg = TrainConfig()
        >>> cfg.loss.gamma = 1.5
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     try:
        ...         run_from_cli(cfg)
        ...     except SystemExit as exit:
        ...         print("exit status", exit.code)
        error: loss.gamma must be in [0, 1), got 1.5
        exit status 2
        >>> cfg = TrainConfig(mode="transfer")
        >>> cfg.transfer.checkpoint = "no/such/checkpoint.pt"
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     try:
        ...         run_from_cli(cfg)
        ...     except SystemExit as exit:
        ...         print("exit status", exit.code)
        error: transfer.checkpoint: no checkpoint at 'no/such/checkpoint.pt'
        exit status 2
    """
    hydra = _hydra()
    hydra_dir = Path(hydra.runtime.output_dir) if hydra is not None else None
    # at once, not only at the end: a run killed with SIGKILL must not leave it empty
    # behind (the run makes the folder again if it is its output folder)
    _remove_if_empty(hydra_dir)
    try:
        check_cli_config(cfg)
        result = run(cfg)
    except _USER_ERRORS as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(3)
    except RunInterrupted as stop:
        print(
            f"{stop}: checkpoint written to {display_path(stop.checkpoint)}\n"
            f"resume with: {resume_command(stop.output_dir)}",
            file=sys.stderr,
        )
        sys.exit(stop.status)
    except KeyboardInterrupt:
        print(
            "error: interrupted twice: stopped at once, without a final checkpoint (the "
            "last periodic one, if any, is intact)",
            file=sys.stderr,
        )
        sys.exit(128 + signal.SIGINT)
    finally:
        _remove_if_empty(hydra_dir)
    with RunLog(result.output_dir, progress=False):  # printed, and the run's log gets it
        for line in result_lines(result, cfg, label, digits):
            say(line)
    return result.score


def table_from_cli(job: Callable[[Any], Path], cfg: Any) -> Path:
    """Runs a results job (``job(cfg)`` writes a Markdown table and returns its path),
    then prints the table and where it went.

    User errors (a bad value, a missing file) print one ``error: ...`` line and exit
    with status 2, as in :func:`run_from_cli`.

    Examples:
        >>> import contextlib, tempfile
        >>> from pathlib import Path
        >>> def job(cfg):
        ...     path = Path(tempfile.mkdtemp()) / "table.md"
        ...     path.write_text(f"| seeds | {cfg} |")
        ...     return path
        >>> _ = table_from_cli(job, 3)  # doctest: +ELLIPSIS
        | seeds | 3 |
        results written to ...
        >>> def bad(cfg):
        ...     raise ConfigError(f"seeds must be a non-empty list, got {cfg!r}")
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     try:
        ...         table_from_cli(bad, [])
        ...     except SystemExit as exit:
        ...         print("exit status", exit.code)
        error: seeds must be a non-empty list, got []
        exit status 2
    """
    try:
        table = job(cfg)
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(table.read_text())
    print(f"results written to {table.parent}")
    return table
