"""What the example scripts share: run a config, report user errors in one paragraph."""

from __future__ import annotations

import difflib
import shlex
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torchrl_sosf.experiments.checkpoint import CheckpointError, DiskSpaceError
from torchrl_sosf.experiments.config import ConfigError, settings
from torchrl_sosf.experiments.guards import RunInterrupted, display_path
from torchrl_sosf.experiments.loop import NonFiniteError, run

__all__ = ["run_from_cli", "table_from_cli", "check_cli_config", "resume_command"]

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


def _unknown_key(path: str, known: list[str]) -> str:
    section, _, _ = path.rpartition(".")
    siblings = sorted(k for k in known if k.rpartition(".")[0] == section) or sorted(
        {k.split(".")[0] for k in known}
    )
    close = difflib.get_close_matches(path, known, n=1)
    hint = f": did you mean {close[0]}?" if close else ""
    where = f"the keys of {section}" if section else "the top-level keys"
    return f"unknown key {path!r} (added with +){hint} ({where}: {', '.join(siblings)})"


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


def _remove_if_empty(folder: Path | None) -> None:
    """Hydra makes its run folder before the run starts: remove it if nothing went in."""
    if folder is not None and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


def run_from_cli(cfg: Any, label: str = "score", digits: int = 3) -> float:
    """Runs ``cfg`` and prints its score and output folder.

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
    print(
        f"{label}: {result.score:.{digits}f} mean reward per step over the last "
        f"{cfg.metric_window} steps (greedy eval: {result.eval_score:.{digits}f}); "
        f"{result.num_parameters:,} parameters\n"
        f"results written to {display_path(result.output_dir)} (metrics.csv, summary.json, "
        f"checkpoint.pt, config.yaml, train.log)"
    )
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
