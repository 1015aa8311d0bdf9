"""What the example scripts share: run a config, report user errors in one paragraph."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torchrl_sosf.experiments.config import ConfigError
from torchrl_sosf.experiments.loop import NonFiniteError, run

__all__ = ["run_from_cli", "table_from_cli"]


def run_from_cli(cfg: Any, label: str = "score", digits: int = 3) -> float:
    """Runs ``cfg`` and prints its score and output folder.

    A bad config value or a missing checkpoint is a user error: it is printed as
    one ``error: ...`` line naming the field, and the process exits with status 2
    instead of showing a traceback. A run stopped by a non-finite loss, gradient or
    parameter (``on_nonfinite=stop``) prints which one and exits with status 3; its
    last good checkpoint is left as it was.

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
    try:
        result = run(cfg)
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(3)
    print(
        f"{label}: {result.score:.{digits}f} mean reward per step over the last "
        f"{cfg.metric_window} steps (greedy eval: {result.eval_score:.{digits}f}); "
        f"{result.num_parameters:,} parameters\n"
        f"results written to {result.output_dir} (metrics.csv, summary.json, "
        f"checkpoint.pt, config.yaml)"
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
