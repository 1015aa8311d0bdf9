"""Standard plots of one run: its ``metrics.csv`` -> learning curve, losses, diagnostics PNGs.

Command line (installed as ``sosf-plot``; also ``python examples/rendering/plot_run.py``)::

    sosf-plot runs/<run>                 # writes runs/<run>/plots/*.png
    sosf-plot runs/<run>/metrics.csv --out figures/
    sosf-plot runs/linear runs/second_order --labels linear second-order --out figures/
                                         # several runs: figures/comparison.png

Examples:
    >>> import csv, tempfile
    >>> from pathlib import Path
    >>> run_dir = Path(tempfile.mkdtemp())
    >>> with open(run_dir / "metrics.csv", "w", newline="") as f:
    ...     w = csv.writer(f)
    ...     _ = w.writerow(["frames", "train/reward_per_step", "eval/reward_per_step", "train/loss_psi"])
    ...     w.writerows([[1024, -3.4, "nan", ""], [2048, -2.0, -1.5, 0.3], [3072, -1.4, -1.2, 0.1]])
    >>> paths = plot_run(run_dir)
    >>> sorted(p.name for p in paths)
    ['learning_curve.png', 'losses.png']
    >>> read_metrics(run_dir / "metrics.csv")["train/loss_psi"]  # empty cells -> nan
    [nan, 0.3, 0.1]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["read_metrics", "plot_run", "plot_comparison", "main", "LOSS_KEYS", "DIAGNOSTIC_KEYS"]

LOSS_KEYS = ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction", "loss_q")
DIAGNOSTIC_KEYS = (
    "td_error_psi",
    "td_error_lambda",
    "lambda_trace",
    "reward_error",
    "psi_norm",
    "epsilon",
    "fps",
)


def _float(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:  # empty cell: the value was not logged for that batch
        return math.nan


def read_metrics(path: str | Path) -> dict[str, list[float]]:
    r"""Reads a run's ``metrics.csv`` into ``{column: values}`` (missing cells are nan).

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> path = Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> _ = path.write_text("frames,train/loss_psi\n1024,\n2048,0.5\n")
        >>> read_metrics(path)
        {'frames': [1024.0, 2048.0], 'train/loss_psi': [nan, 0.5]}
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"metrics: no metrics.csv at {str(path)!r}")
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (UnicodeDecodeError, csv.Error) as err:
        raise ValueError(f"metrics: {str(path)!r} is not a metrics CSV ({err})") from None
    if not rows or "frames" not in rows[0]:
        raise ValueError(f"metrics: {str(path)!r} has no rows or no 'frames' column")
    return {key: [_float(r[key] or "") for r in rows] for key in rows[0]}


def _has_data(values: Sequence[float]) -> bool:
    return any(math.isfinite(v) for v in values)


def _eval_points(
    frames: Sequence[float], values: Sequence[float], eval_frames: Sequence[float] | None
) -> list[tuple[float, float]]:
    """The rows where an evaluation's result first appears.

    ``metrics.csv`` repeats the latest greedy evaluation on every row until the next
    one, and ``eval/frames`` says which evaluation a row repeats. A CSV without that
    column (runs before it) gives the rows where the value changes instead, so two
    evaluations in a row with the same result then show as one point.

    Examples:
        >>> nan = float("nan")
        >>> _eval_points([1, 2, 3, 4, 5], [nan, 0.0, 0.0, 0.0, 0.5], [nan, 2, 2, 4, 5])
        [(2, 0.0), (4, 0.0), (5, 0.5)]
        >>> _eval_points([1, 2, 3, 4, 5], [nan, 0.0, 0.0, 0.0, 0.5], None)
        [(2, 0.0), (5, 0.5)]
    """
    marks = values if eval_frames is None else eval_frames
    points, last = [], math.nan
    for f, v, mark in zip(frames, values, marks):
        if math.isfinite(v) and mark != last:
            points.append((f, v))
        last = mark
    return points


def _frames_axis(ax) -> None:
    """Label the x axis ``frames`` with short tick labels (``200k``, not ``200000``)."""
    from matplotlib.ticker import EngFormatter

    ax.set_xlabel("frames")
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))


def _plot_series(ax, frames: Sequence[float], m: dict, key: str, label: str) -> None:
    """A training series as a line, an evaluation series as its points with markers."""
    if key.startswith("eval"):
        points = _eval_points(frames, m[key], m.get("eval/frames"))
        if "eval/frames" in m:
            ax.plot(*zip(*points), label=label, marker="o")
        else:  # older runs: the value held from row to row, a marker where it changes
            held = [(f, v) for f, v in zip(frames, m[key]) if math.isfinite(v)]
            (line,) = ax.plot(*zip(*held), label=label, drawstyle="steps-post")
            ax.plot(*zip(*points), marker="o", linestyle="none", color=line.get_color())
    else:
        ax.plot(*zip(*[(f, v) for f, v in zip(frames, m[key]) if math.isfinite(v)]), label=label)


def plot_run(run: str | Path, out_dir: str | Path | None = None, dpi: int = 120) -> list[Path]:
    r"""Writes the standard plots of a run; returns the PNG paths.

    Args:
        run: a run folder (holding ``metrics.csv``) or the CSV itself.
        out_dir: where the PNGs go. Default ``<run folder>/plots``.
        dpi: resolution of the PNGs.

    Writes ``learning_curve.png`` (mean training reward per step over the last
    ``metric_window`` steps, the paper's metric, and the greedy evaluation),
    ``success.png`` where the run logged them (goal-reached rate and return per
    episode, training window and greedy evaluation), ``losses.png`` (the four loss terms, log scale) and, where the run logged them,
    ``diagnostics.png`` (TD errors, tr(Lambda), reward-prediction error, ||psi||,
    epsilon, frames/s). Plots without data are skipped.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> run_dir = Path(tempfile.mkdtemp())
        >>> _ = (run_dir / "metrics.csv").write_text(
        ...     "frames,train/reward_per_step,train/psi_norm\n1024,-3.4,1.0\n2048,-2.1,2.5\n")
        >>> [p.relative_to(run_dir).as_posix() for p in plot_run(run_dir)]
        ['plots/learning_curve.png', 'plots/diagnostics.png']
    """
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    csv_path = _metrics_csv(run)
    out = Path(out_dir) if out_dir is not None else csv_path.parent / "plots"
    out.mkdir(parents=True, exist_ok=True)
    m = read_metrics(csv_path)
    title = csv_path.parent.name
    written: list[Path] = []

    def save(fig, name: str) -> None:
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        written.append(path)

    for name, figure in (
        ("learning_curve.png", _learning_curve_figure),
        # success beside the per-step score (which hovering next to a goal can game)
        ("success.png", _success_figure),
        ("losses.png", _losses_figure),
    ):
        fig = figure(m)  # None: nothing of it logged
        if fig is not None:
            save(fig, name)
    diags = [k for k in DIAGNOSTIC_KEYS if _has_data(m.get(f"train/{k}", []))]
    if diags:
        save(_diagnostics_figure(m, diags), "diagnostics.png")
    if not written:
        raise ValueError(f"metrics: {str(csv_path)!r} has no reward or loss values to plot")
    return written


def _learning_curve_figure(m: dict[str, list[float]]):
    """``learning_curve.png``: the training window's and the greedy evaluation's reward
    per step (``None``: the run logged neither)."""
    import matplotlib.pyplot as plt

    curves = [
        (k, lbl)
        for k, lbl in (
            ("train/reward_per_step", "train (epsilon-greedy, last window)"),
            ("eval/reward_per_step", "greedy evaluation"),
        )
        if k in m and _has_data(m[k])
    ]
    if not curves:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, label in curves:
        _plot_series(ax, m["frames"], m, key, label)
    _frames_axis(ax)
    ax.set_ylabel("mean reward per step")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def _success_figure(m: dict[str, list[float]]):
    """``success.png``: goal-reached rate and return per episode, one panel each, training
    window and greedy evaluation (``None``: the run logged none of them)."""
    import matplotlib.pyplot as plt

    panels = [
        (name, [(k, lbl) for k, lbl in pairs if k in m and _has_data(m[k])])
        for name, pairs in (
            (
                "goal reached (share of episodes)",
                (
                    ("train/goal_reached", "train (epsilon-greedy, last window)"),
                    ("eval/goal_reached", "greedy evaluation"),
                ),
            ),
            (
                "return per episode",
                (
                    ("train/episode_return", "train (epsilon-greedy, last window)"),
                    ("eval/episode_return", "greedy evaluation"),
                ),
            ),
        )
    ]
    panels = [(name, series) for name, series in panels if series]
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    for ax, (name, series) in zip(axes.flat, panels):
        for key, label in series:
            _plot_series(ax, m["frames"], m, key, label)
        _frames_axis(ax)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def _losses_figure(m: dict[str, list[float]]):
    """``losses.png``: the loss terms on a log scale (``None``: none logged)."""
    import matplotlib.pyplot as plt

    losses = [k for k in LOSS_KEYS if _has_data(m.get(f"train/{k}", []))]
    if not losses:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for key in losses:
        ax.plot(m["frames"], m[f"train/{key}"], label=key)
    ax.set_yscale("log")
    _frames_axis(ax)
    ax.set_ylabel("loss (mean over the batch's updates)")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def _diagnostics_figure(m: dict[str, list[float]], diags: Sequence[str]):
    """The small panels of ``diagnostics.png``, one per logged diagnostic."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter, MaxNLocator

    cols = 3
    rows = math.ceil(len(diags) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    for ax, key in zip(axes.flat, diags):
        ax.plot(m["frames"], m[f"train/{key}"])
        ax.set_title(key, fontsize=9)
        # short labels (300k), and few of them: a 3-inch panel holds 4
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(diags) :]:
        ax.axis("off")
    for i, ax in enumerate(list(axes.flat)[: len(diags)]):
        if i + cols >= len(diags):  # the lowest panel of its column names the x axis
            ax.set_xlabel("frames", fontsize=8)
    return fig


def _metrics_csv(run: str | Path) -> Path:
    run = Path(run)
    return run if run.suffix == ".csv" else run / "metrics.csv"


COMPARISON_PANELS = (
    ("eval/goal_reached", "greedy evaluation: goal reached"),
    ("eval/episode_return", "greedy evaluation: return per episode"),
    ("train/goal_reached", "training (epsilon-greedy): goal reached"),
    ("train/episode_return", "training (epsilon-greedy): return per episode"),
    ("eval/reward_per_step", "greedy evaluation: reward per step"),
    ("train/reward_per_step", "training: reward per step"),
)
"""The panels of ``comparison.png`` (those no run logged are left out)."""


def plot_comparison(
    runs: Sequence[str | Path],
    out_dir: str | Path,
    labels: Sequence[str] | None = None,
    dpi: int = 120,
) -> Path:
    r"""Several runs' curves on shared axes (e.g. linear against second-order SF).

    Args:
        runs: run folders (each holding ``metrics.csv``) or the CSVs themselves.
        out_dir: where ``comparison.png`` goes.
        labels: one legend label per run; default each run's folder name.
        dpi: resolution of the PNG.

    One panel per series of :data:`COMPARISON_PANELS` that some run logged: the
    success measures (goal reached, return per episode) first, the per-step score last.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> root = Path(tempfile.mkdtemp())
        >>> for name, rate in (("linear", 0.0), ("second_order", 0.5)):
        ...     (root / name).mkdir()
        ...     _ = (root / name / "metrics.csv").write_text(
        ...         "frames,eval/goal_reached,eval/frames\n"
        ...         f"1000,0.0,1000\n2000,{rate},2000\n")
        >>> plot_comparison([root / "linear", root / "second_order"], root).name
        'comparison.png'
        >>> plot_comparison([root / "linear"], root, labels=["a", "b"])
        Traceback (most recent call last):
        ...
        ValueError: labels: 2 labels for 1 runs; give one per run
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("runs: give at least one run folder or metrics.csv")
    paths = [_metrics_csv(r) for r in runs]
    labels = [p.parent.name for p in paths] if labels is None else list(labels)
    if len(labels) != len(paths):
        raise ValueError(f"labels: {len(labels)} labels for {len(paths)} runs; give one per run")
    metrics = [read_metrics(p) for p in paths]
    panels = [
        (key, name)
        for key, name in COMPARISON_PANELS
        if any(_has_data(m.get(key, [])) for m in metrics)
    ]
    if not panels:
        keys = ", ".join(k for k, _ in COMPARISON_PANELS)
        raise ValueError(f"metrics: none of the runs logged any of {keys}")
    cols = min(2, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 3.6 * rows), squeeze=False)
    for ax, (key, name) in zip(axes.flat, panels):
        for m, label in zip(metrics, labels):
            if _has_data(m.get(key, [])):
                _plot_series(ax, m["frames"], m, key, label)
        ax.set_title(name, fontsize=9)
        _frames_axis(ax)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    fig.tight_layout()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "comparison.png"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    r"""``sosf-plot RUN [RUN ...] [--labels L ...] [--out DIR]``: plots, prints the PNG paths.

    One run: its standard plots (:func:`plot_run`). Several runs: their curves on
    shared axes in ``DIR/comparison.png`` (:func:`plot_comparison`; ``--out`` needed).

    A missing folder or a file that is not a run's ``metrics.csv`` prints one
    ``error: ...`` line and exits with status 2 (no traceback).

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> run_dir = Path(tempfile.mkdtemp())
        >>> _ = (run_dir / "metrics.csv").write_text("frames,train/loss_psi\n1,0.5\n2,0.25\n")
        >>> main([str(run_dir), "--out", str(run_dir / "figs")])  # doctest: +ELLIPSIS
        /.../figs/losses.png
        0
        >>> import contextlib, sys
        >>> with contextlib.redirect_stderr(sys.stdout):
        ...     main([str(run_dir / "nowhere")])  # doctest: +ELLIPSIS
        error: metrics: no metrics.csv at '/.../nowhere/metrics.csv'
        2
    """
    parser = argparse.ArgumentParser(
        prog="sosf-plot", description="Plot a torchrl-sosf run's metrics.csv as PNGs."
    )
    parser.add_argument(
        "run", nargs="+", help="run folder (holding metrics.csv) or the CSV file; several: compare"
    )
    parser.add_argument(
        "--out", default=None, help="output folder (one run: default <run>/plots; several: needed)"
    )
    parser.add_argument("--labels", nargs="+", default=None, help="legend labels, one per run")
    parser.add_argument("--dpi", type=int, default=120)
    args = parser.parse_args(argv)
    try:
        if len(args.run) > 1 or args.labels is not None:
            if args.out is None:
                raise ValueError("--out: comparing runs needs an output folder")
            paths = [plot_comparison(args.run, args.out, args.labels, dpi=args.dpi)]
        else:
            paths = plot_run(args.run[0], args.out, dpi=args.dpi)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0  # exit status of the console command


if __name__ == "__main__":
    raise SystemExit(main())
