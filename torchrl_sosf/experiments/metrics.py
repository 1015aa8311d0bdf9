"""Where a run's per-batch metrics go: ``metrics.csv``, the TorchRL logger, the progress bar."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

__all__ = ["MetricsWriter", "LOGGED_LOSS_KEYS"]

# columns of metrics.csv besides the per-batch ones (absent before learning starts)
LOGGED_LOSS_KEYS = (
    "loss_psi",
    "loss_lambda",
    "loss_reward",
    "loss_reconstruction",
    "loss_q",
    "td_error",
    "td_error_psi",
    "td_error_lambda",
    "lambda_trace",
    "reward_error",
    "psi_norm",
)


def _restore_rows(path: Path, num_rows: int) -> list[str] | None:
    """Cuts ``path`` back to its first ``num_rows`` rows; returns its columns.

    (Counting rows, not reading their frames: a kill can leave a half-written last line.)
    """
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames
        rows = [r for _, r in zip(range(num_rows), reader)]
    if not fields:
        return None
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
    return list(fields)


class MetricsWriter:
    """One row per collected batch to ``metrics.csv``, the logger and the progress bar.

    The CSV's columns are fixed by its first row (plus :data:`LOGGED_LOSS_KEYS`, absent
    before learning starts); a resumed run first cuts the file back to the ``rows`` its
    checkpoint covers and appends with the same columns. Use it as a context manager.

    Args:
        path: the CSV file.
        logger: a TorchRL logger or ``None``; it gets every finite float but ``frames``.
        rows: rows to keep from an earlier run (``None``: a new file).
        progress: tqdm keyword arguments (``total``, ``initial``, ``disable``, ...).

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> with MetricsWriter(path, progress={"disable": True}) as metrics:
        ...     metrics.write({"frames": 8, "updates": 0, "train/reward_per_step": -1.0}, 8)
        ...     metrics.write({"frames": 16, "updates": 2, "train/reward_per_step": -0.5}, 8)
        >>> with MetricsWriter(path, rows=1, progress={"disable": True}) as metrics:
        ...     metrics.write({"frames": 16, "updates": 2, "train/reward_per_step": -0.2}, 8)
        >>> [(r["frames"], r["train/reward_per_step"]) for r in csv.DictReader(open(path))]
        [('8', '-1.0'), ('16', '-0.2')]
    """

    def __init__(
        self, path: Path, logger=None, *, rows: int | None = None, progress: dict | None = None
    ) -> None:
        self.path = Path(path)
        self.logger = logger
        self.rows = rows or 0
        self.fields = _restore_rows(self.path, rows) if rows is not None else None
        self._progress = dict(unit="frame", dynamic_ncols=True, **(progress or {}))
        self._file: Any = None  # opened by __enter__
        self._writer: Any = None
        self.pbar: Any = None

    def __enter__(self) -> MetricsWriter:
        self._file = open(self.path, "a" if self.fields else "w", newline="")  # noqa: SIM115
        if self.fields:
            self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        self.pbar = tqdm(**self._progress)
        return self

    def __exit__(self, *exc) -> None:
        self.pbar.close()
        self._file.close()

    def write(self, row: dict[str, Any], frames: int, postfix: dict | None = None) -> None:
        """Appends ``row`` (flushed), logs it, advances the bar by ``frames``."""
        if self._writer is None:  # columns fixed by the first row (+ losses absent before)
            self.fields = sorted(
                set(row) | {f"train/{k}" for k in LOGGED_LOSS_KEYS},
                key=lambda k: (k != "frames", k != "updates", k),
            )
            self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
            self._writer.writeheader()
        self._writer.writerow(row)
        self.rows += 1
        self._file.flush()
        if self.logger is not None:
            for k, v in row.items():
                if k != "frames" and isinstance(v, float) and math.isfinite(v):
                    self.logger.log_scalar(k, v, step=row["frames"])
        self.pbar.update(frames)
        if postfix:
            self.pbar.set_postfix(**postfix)

    def sync(self) -> None:
        """fsyncs the rows written so far (before a checkpoint that counts them)."""
        os.fsync(self._file.fileno())
