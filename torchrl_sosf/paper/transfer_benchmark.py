"""Transfer benchmark: frames to reach the test goals, per transfer mode, against learning
from scratch (``examples/transfer_benchmark.py``).

For every variant, model and seed: train on the train goals (the reproduction's training
cell, :mod:`torchrl_sosf.paper.reproduce`), then transfer the checkpoint to the test goals
with each ``transfer.mode`` (``reward``, ``sf``, ``finetune``), and train two controls from
scratch on the test goals: the same SF model, and (Axes) the stock TorchRL DQN of
``benchmarks/axes_dqn_control.py``. Every transfer and control run is evaluated greedily
every ``eval_interval`` frames on the test goals; its *frames to 80 %* is the first
evaluation whose greedy goal-reached rate is at least ``threshold``. Writes, under
``output_dir``:

* ``results.md``: per (variant, model, arm) the frames to 80 % (mean and range over the
  seeds that reached it), how many seeds reached it, the ratio to the SF model's
  from-scratch frames, the final greedy goal-reached rate and return per episode, the
  summed wall time;
* ``cells.csv`` (one row per run) and ``curves.csv`` (every evaluation of every run);
* ``curves_<variant>.png``: greedy test-goal reach against frames, one panel per model;
* ``runs/<variant>_<model>_seed<seed>_{train,transfer_<mode>,scratch}/``: each run's folder.

A multi-task checkpoint (Axes / Reacher easy: ``model.num_policies``) gets reward rows
for the test tasks; with ``sf`` and ``finetune``, test task ``t`` retrains policy ``t mod
num_policies`` (:func:`~torchrl_sosf.experiments.builders.policy_of_task`).
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from torchrl_sosf.envs.axes import VARIANTS
from torchrl_sosf.experiments.config import (
    TRANSFER_MODES,
    ConfigError,
    TrainConfig,
    as_dict,
    flatten_config,
    settings,
)
from torchrl_sosf.paper.reproduce import (
    MODEL_LABELS,
    MODELS,
    ReproduceConfig,
    _base_config,
    _finished,
)

ENVIRONMENTS = ("axes", "reacher")
RUN_MODES = ("train", "reuse")
# what a row of cells.csv is: a transfer mode, or one of the two from-scratch controls
SCRATCH, DQN, SOURCE = "scratch", "dqn", "source"


@dataclass
class TransferBenchmarkConfig:
    """What to run; the presets (``preset=axes|axes_fast|reacher``) set the sizes.

    Examples:
        >>> tc = TransferBenchmarkConfig(variants=["hard"], modes=["sf", "finetune"])
        >>> tc.environment, tc.threshold, tc.transfer_frames, tc.scratch_frames
        ('axes', 0.8, 60000, 150000)
        >>> _validate(TransferBenchmarkConfig(modes=["psi"]))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: modes must be a non-empty list of
        ('reward', 'sf', 'finetune'), got ['psi']
    """

    environment: str = "axes"  # axes | reacher
    output_dir: str = "runs/transfer_benchmark_axes"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    models: list[str] = field(default_factory=lambda: ["linear", "second_order"])
    modes: list[str] = field(default_factory=lambda: list(TRANSFER_MODES))
    scratch: bool = True  # the SF model trained from scratch on the test goals
    dqn_control: bool = True  # the stock DQN from scratch on the test goals (Axes only)
    workers: int = 2  # parallel chains, each single-threaded
    train_frames: int = 300_000  # the training run a transfer starts from
    train_annealing_frames: int = 250_000
    transfer_frames: int = 60_000
    scratch_frames: int = 150_000
    # in transfer and scratch runs alike: epsilon 1 -> exploration.eps_end over
    # annealing_frames, and the random frames before the first update
    annealing_frames: int = 50_000
    init_random_frames: int = 1_024
    eval_interval: int = 5_000
    threshold: float = 0.8
    loss: str = "sf_dqn"  # the learning set-up of every SF run (config.LOSS_SETUPS)
    overrides: dict[str, Any] = field(default_factory=dict)  # every SF run
    variant_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    # the from-scratch SF control's own, per variant (easy: one head per goal id, 8)
    scratch_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    # the transfer runs' own (not the source's, not the from-scratch control's), e.g. a lower
    # exploration.eps_init: a transferred policy already acts. Dotted keys (YAML) or nested
    # ones (the command line: +transfer_overrides.exploration.eps_init=0.2)
    transfer_overrides: dict[str, Any] = field(default_factory=dict)
    progress: bool = False
    # "reuse": a run whose folder holds a finished run of the same config is read back;
    # any other run folder under output_dir/runs is removed and run again ("train": all)
    runs: str = "reuse"


def _validate(tc: TransferBenchmarkConfig) -> None:
    if tc.environment not in ENVIRONMENTS:
        raise ConfigError(f"environment must be one of {ENVIRONMENTS}, got {tc.environment!r}")
    for name, allowed in (
        ("variants", VARIANTS),
        ("models", tuple(MODELS)),
        ("modes", TRANSFER_MODES),
    ):
        bad = [v for v in getattr(tc, name) if v not in allowed]
        if bad or not getattr(tc, name):
            raise ConfigError(
                f"{name} must be a non-empty list of {allowed}, got {getattr(tc, name)!r}"
            )
    if not tc.seeds:
        raise ConfigError("seeds must be a non-empty list of ints, got []")
    if tc.runs not in RUN_MODES:
        raise ConfigError(f"runs must be one of {RUN_MODES}, got {tc.runs!r}")
    fields = settings()
    named = [("transfer_overrides", tc.transfer_overrides)] + [
        (f"scratch_overrides.{v}", o) for v, o in tc.scratch_overrides.items()
    ]
    for where, overrides in named:
        for key in flatten_config(overrides):
            if key not in fields:
                raise ConfigError(
                    f"{where}: {key!r} is not a config field (the fields: python "
                    "examples/train.py --cfg job)"
                )
    if not 0 < tc.threshold <= 1:
        raise ConfigError(f"threshold must be a goal-reached rate in (0, 1], got {tc.threshold}")
    for name in ("train_frames", "transfer_frames", "scratch_frames", "eval_interval"):
        if getattr(tc, name) < 1:
            raise ConfigError(f"{name} must be >= 1, got {getattr(tc, name)}")
    if tc.dqn_control and tc.environment != "axes":
        raise ConfigError(
            f"dqn_control=true runs benchmarks/axes_dqn_control.py, Axes only; got environment="
            f"{tc.environment!r}: set dqn_control=false (Reacher's control: "
            "benchmarks/reacher_dqn_control.py)"
        )


def _reproduce_config(tc: TransferBenchmarkConfig) -> ReproduceConfig:
    """The reproduction settings the runs share (its :func:`_base_config` builds them)."""
    return ReproduceConfig(
        environment=tc.environment,
        loss=tc.loss,
        overrides=dict(tc.overrides),
        variant_overrides={k: dict(v) for k, v in tc.variant_overrides.items()},
        progress=False,
    )


def _config(tc: TransferBenchmarkConfig, variant, model, seed, arm: str, root: Path):
    """The :class:`TrainConfig` of one run: ``arm`` is ``train`` (the source), a transfer
    mode or ``scratch``."""
    name = {"train": "train", SCRATCH: SCRATCH}.get(arm, f"transfer_{arm}")
    out = root / "runs" / f"{variant}_{model}_seed{seed}_{name}"
    cfg = _base_config(_reproduce_config(tc), variant, model, seed, out)
    cfg.progress = tc.progress
    if arm == "train":
        cfg.collector.total_frames = tc.train_frames
        cfg.exploration.annealing_frames = tc.train_annealing_frames
        return cfg
    cfg.env.goals = "test"
    cfg.eval.interval_frames = tc.eval_interval
    cfg.exploration.annealing_frames = tc.annealing_frames
    cfg.collector.init_random_frames = tc.init_random_frames
    if arm == SCRATCH:
        cfg.collector.total_frames = tc.scratch_frames
        return _override(cfg, tc.scratch_overrides.get(variant, {}))
    cfg.mode = "transfer"
    cfg.transfer.mode = arm
    cfg.transfer.checkpoint = str(
        root / "runs" / f"{variant}_{model}_seed{seed}_train" / "checkpoint.pt"
    )
    cfg.collector.total_frames = tc.transfer_frames
    return _override(cfg, tc.transfer_overrides)


def _override(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with ``overrides`` set (dotted or nested keys, checked by :func:`_validate`)."""
    from omegaconf import OmegaConf

    structured = OmegaConf.structured(cfg)
    for key, value in flatten_config(overrides).items():
        OmegaConf.update(structured, key, value, merge=False)
    return OmegaConf.to_object(structured)


# fields that do not change what a run computes
_CONTROL_FIELDS = ("output_dir", "progress", "progress_position", "resume", "logger.backend")


def _same_config(run_dir: Path, cfg: TrainConfig) -> bool:
    """Whether ``run_dir``'s run was made with ``cfg`` (every field but where it wrote and
    how it reported; a field its config.yaml lacks counts as its default)."""
    from omegaconf import OmegaConf

    saved = flatten_config(OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")))
    wanted = flatten_config(as_dict(cfg))
    specs = settings()
    return all(
        saved.get(key, specs[key].default) == value
        for key, value in wanted.items()
        if key not in _CONTROL_FIELDS and key in specs
    )


def _run_or_reuse(tc: TransferBenchmarkConfig, cfg: TrainConfig) -> Path:
    from torchrl_sosf.experiments.loop import run

    out = Path(cfg.output_dir)
    done = _finished(out, cfg.collector.total_frames)
    if tc.runs == "reuse" and done is not None and _same_config(out, cfg):
        return out
    if out.exists():  # an unfinished run, or one of another config: start it again
        import shutil

        why = "unfinished" if done is None else "made with another config"
        if tc.runs == "train":
            why = "runs=train"
        print(f"[transfer-benchmark] {out}: {why}; removed and run again", flush=True)
        shutil.rmtree(out)
    run(cfg)
    return out


def eval_curve(run_dir: Path) -> list[tuple[int, float, float]]:
    """``(frames, greedy goal-reached, greedy return per episode)`` at each evaluation of
    a run, from its ``metrics.csv``.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "metrics.csv").write_text(
        ...     "frames,eval/frames,eval/goal_reached,eval/episode_return\\n"
        ...     "1024,nan,nan,nan\\n5120,5120,0.5,-20\\n6144,5120,0.5,-20\\n10240,10240,1,-5\\n"
        ... )
        >>> eval_curve(d)
        [(5120, 0.5, -20.0), (10240, 1.0, -5.0)]
    """
    curve: list[tuple[int, float, float]] = []
    with open(run_dir / "metrics.csv") as f:
        for row in csv.DictReader(f):
            frames = row.get("eval/frames", "")
            if frames in ("", "nan") or (curve and curve[-1][0] == int(float(frames))):
                continue
            curve.append(
                (
                    int(float(frames)),
                    float(row["eval/goal_reached"]),
                    float(row["eval/episode_return"]),
                )
            )
    return curve


def frames_to(curve, threshold: float) -> int | None:
    """The first evaluation's frames whose goal-reached rate is ``>= threshold`` (None: never).

    Examples:
        >>> frames_to([(5000, 0.5, -9.0), (10000, 0.85, -6.0), (15000, 0.6, -8.0)], 0.8)
        10000
        >>> frames_to([(5000, 0.5, -9.0)], 0.8) is None
        True
    """
    return next((f for f, goal, _ in curve if goal >= threshold), None)


def _cell(tc, variant, model, seed, arm, curve, wall_s, run_dir) -> dict[str, Any]:
    last = curve[-1] if curve else (0, float("nan"), float("nan"))
    return {
        "variant": variant,
        "model": model,
        "arm": arm,
        "seed": seed,
        "frames_to_threshold": frames_to(curve, tc.threshold),
        "final_goal_reached": last[1],
        # the last evaluations are noisy (Reacher: one greedy round each): their mean too
        "last3_goal_reached": statistics.fmean(g for _, g, _ in curve[-3:])
        if curve
        else float("nan"),
        "final_return": last[2],
        "frames": last[0],
        "wall_s": wall_s,
        "run_dir": str(run_dir),
        "curve": curve,
    }


def _sf_cell(tc, variant, model, seed, arm, out: Path, start=()) -> dict[str, Any]:
    summary = json.loads((out / "summary.json").read_text())
    curve = [*start, *eval_curve(out)]
    return _cell(tc, variant, model, seed, arm, curve, summary["wall_time_s"], out)


@torch.no_grad()
def _zero_shot(cfg: TrainConfig) -> list[tuple[int, float, float]]:
    """The source model's greedy policy on the test goals, before any transfer frame
    (``[]`` for a multi-task source: it has no reward rows for the test tasks)."""
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.loop import evaluate_policy
    from torchrl_sosf.experiments.run_setup import apply_transfer_source

    trained = apply_transfer_source(cfg)  # the source's model, as the transfer runs take it
    assert trained is not None
    if cfg.model.num_policies is not None:
        return []
    env = builders.make_env(cfg.env, num_envs=cfg.eval.num_envs, seed=cfg.seed + 10_000)
    model = builders.make_model(cfg, env)
    model.load_state_dict(trained["model"])
    result = evaluate_policy(model, env, cfg.eval.steps)
    env.close()
    return [(0, result.goal_reached, result.episode_return)]


def _run_chain(args: tuple) -> list[dict[str, Any]]:
    """Source training, every transfer mode, the SF from-scratch control: one chain."""
    tc, variant, model, seed, root = args
    torch.set_num_threads(1)
    rows = []
    source = _run_or_reuse(tc, _config(tc, variant, model, seed, "train", root))
    zero_shot = _zero_shot(_config(tc, variant, model, seed, "finetune", root))
    if zero_shot:
        rows.append(_cell(tc, variant, model, seed, SOURCE, zero_shot, 0.0, source))
    for mode in tc.modes:
        out = _run_or_reuse(tc, _config(tc, variant, model, seed, mode, root))
        # finetune's model at frame 0 is the source's: its zero-shot evaluation
        start = zero_shot if mode == "finetune" else ()
        rows.append(_sf_cell(tc, variant, model, seed, mode, out, start))
    if tc.scratch:
        out = _run_or_reuse(tc, _config(tc, variant, model, seed, SCRATCH, root))
        rows.append(_sf_cell(tc, variant, model, seed, SCRATCH, out))
    return rows


def _run_dqn(args: tuple) -> list[dict[str, Any]]:
    """The stock DQN control from scratch on the test goals (benchmarks/axes_dqn_control.py)."""
    tc, variant, seed, root = args
    import importlib.util

    torch.set_num_threads(1)
    out = root / "runs" / f"{variant}_dqn_seed{seed}_scratch"
    summary_path = out / "summary.json"
    want = {
        "variant": variant,
        "seed": seed,
        "frames": tc.scratch_frames,
        "eval_every": tc.eval_interval,
        "anneal_frames": tc.annealing_frames,
        "init_random_frames": tc.init_random_frames,
    }
    if tc.runs == "reuse" and summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        if all(summary.get(k) == v for k, v in want.items()):
            return [_cell(tc, variant, "dqn", seed, DQN, summary["curve"], summary["wall_s"], out)]
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "axes_dqn_control.py"
    if not script.is_file():
        raise ConfigError(
            f"dqn_control=true needs {script} (a source checkout); set dqn_control=false"
        )
    spec = importlib.util.spec_from_file_location("axes_dqn_control", script)
    assert spec is not None and spec.loader is not None
    control = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(control)
    summary = control.train_dqn(
        variant=variant,
        goals="test",
        frames=tc.scratch_frames,
        seed=seed,
        eval_every=tc.eval_interval,
        anneal_frames=tc.annealing_frames,
        init_random_frames=tc.init_random_frames,
    )
    out.mkdir(parents=True, exist_ok=True)
    summary = {**summary, **want}
    summary_path.write_text(json.dumps(summary))
    curve = [tuple(point) for point in summary["curve"]]
    return [_cell(tc, variant, "dqn", seed, DQN, curve, summary["wall_s"], out)]


def _run_all(tc: TransferBenchmarkConfig, root: Path) -> list[dict[str, Any]]:
    jobs: list[tuple[Any, tuple]] = [
        (_run_chain, (tc, v, m, s, root)) for v in tc.variants for m in tc.models for s in tc.seeds
    ]
    if tc.dqn_control:
        jobs += [(_run_dqn, (tc, v, s, root)) for v in tc.variants for s in tc.seeds]
    rows: list[dict[str, Any]] = []
    workers = max(1, min(tc.workers, len(jobs)))
    if workers == 1:
        for fn, args in jobs:
            rows += fn(args)
        return rows
    with mp.get_context("spawn").Pool(workers) as pool:
        for result in pool.imap_unordered(_call, jobs):
            rows += result
    return rows


def _call(job: tuple) -> list[dict[str, Any]]:
    fn, args = job
    return fn(args)


ARM_LABELS = {
    SOURCE: "the source's policy, zero-shot (0 frames)",
    "reward": "transfer, mode=reward (o, A)",
    "sf": "transfer, mode=sf (o, A, psi, Lambda)",
    "finetune": "transfer, mode=finetune (all)",
    SCRATCH: "from scratch on the test goals (SF)",
    DQN: "from scratch on the test goals (stock DQN)",
}


def _inline(overrides: dict[str, Any]) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in flatten_config(overrides).items())


def _fmt_frames(values: list[int | None], total: int) -> str:
    reached = [v for v in values if v is not None]
    if not reached:
        return f"> {total // 1000}k (none)"
    mean = statistics.fmean(reached) / 1000
    text = f"{mean:.0f}k ({min(reached) // 1000}-{max(reached) // 1000}k)"
    return (
        text
        if len(reached) == len(values)
        else f"{text}; {len(values) - len(reached)} > {total // 1000}k"
    )


def _table(tc: TransferBenchmarkConfig, rows, elapsed: float) -> list[str]:
    thr = f"{tc.threshold:.0%}"
    lines = [
        f"# Transfer benchmark: {tc.environment}",
        "",
        f"Frames until the greedy policy reaches >= {thr} of the test goals (first evaluation, "
        f"every {tc.eval_interval:,} frames; transfer frames only, the source's training not "
        f"counted; finetune's curve starts with the source's zero-shot evaluation at 0 frames, "
        f"as its model is then the source's), over seeds {tc.seeds}; the ratio is to the same "
        f"model trained from scratch on the test goals (mean frames; only when every seed of "
        f"both reached {thr}). "
        f"Final: the last evaluation's greedy goal-reached per seed and mean return per episode. "
        f"Transfer runs: {tc.transfer_frames:,} frames; from scratch: {tc.scratch_frames:,}; "
        f"epsilon 1 -> eps_end over {tc.annealing_frames:,} frames in both (unless set below); "
        f"learning set-up loss={tc.loss}."
        + (
            f" Transfer runs' own settings: {_inline(tc.transfer_overrides)}."
            if tc.transfer_overrides
            else ""
        )
        + "".join(
            f" From scratch on {v}: {_inline(o)}."
            for v, o in tc.scratch_overrides.items()
            if o and v in tc.variants
        ),
        "",
        f"| variant | model | arm | frames to {thr} (mean, range) | seeds reaching {thr} | "
        "ratio to scratch | final greedy goal-reached | mean of the last 3 evaluations | "
        "final return | wall (summed) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {
        (r["variant"], r["model"], r["arm"]): [] for r in rows
    }
    for r in rows:
        by[(r["variant"], r["model"], r["arm"])].append(r)
    order = [SOURCE, *tc.modes, SCRATCH, DQN]
    for variant in tc.variants:
        for model in [*tc.models, "dqn"]:
            scratch = by.get((variant, model, SCRATCH), [])
            scratch_frames = [r["frames_to_threshold"] for r in scratch]
            for arm in order:
                cells = sorted(by.get((variant, model, arm), []), key=lambda r: r["seed"])
                if not cells:
                    continue
                label = MODEL_LABELS.get(model, "DQN")
                frames = [r["frames_to_threshold"] for r in cells]
                total = tc.scratch_frames if arm in (SCRATCH, DQN) else tc.transfer_frames
                ratio = "-"
                if arm in tc.modes and scratch_frames and None not in frames + scratch_frames:
                    ratio = f"{statistics.fmean(frames) / statistics.fmean(scratch_frames):.2f}"
                reached = sum(v is not None for v in frames)
                final = " / ".join(f"{r['final_goal_reached']:.0%}" for r in cells)
                last3 = " / ".join(f"{r['last3_goal_reached']:.0%}" for r in cells)
                ret = statistics.fmean(r["final_return"] for r in cells)
                wall = sum(r["wall_s"] for r in cells) / 60
                to_threshold = "-" if arm == SOURCE else _fmt_frames(frames, total)
                lines.append(
                    f"| {variant} | {label} | {ARM_LABELS[arm]} | {to_threshold} | "
                    f"{reached} / {len(cells)} | {ratio} | {final} | {last3} | {ret:.1f} | "
                    f"{wall:.1f} min |"
                )
    lines += [
        "",
        f"Wall time of this call: {elapsed / 60:.1f} min ({tc.workers} workers; runs read back "
        "with runs=reuse are counted in the summed column only).",
    ]
    return lines


def _plot(tc: TransferBenchmarkConfig, rows, root: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    for variant in tc.variants:
        fig, axes = plt.subplots(
            1, len(tc.models), figsize=(5.5 * len(tc.models), 4), squeeze=False
        )
        for ax, model in zip(axes[0], tc.models):
            for arm in [*tc.modes, SCRATCH, DQN]:
                who = "dqn" if arm == DQN else model
                curves = [
                    r["curve"]
                    for r in rows
                    if (r["variant"], r["model"], r["arm"]) == (variant, who, arm) and r["curve"]
                ]
                if not curves:
                    continue
                n = min(len(c) for c in curves)
                frames = np.array([c[0] for c in curves[0][:n]])
                goal = np.array([[c[1] for c in curve[:n]] for curve in curves]).mean(0)
                ax.plot(frames, goal, label=f"{ARM_LABELS[arm]} ({len(curves)} seeds)")
            ax.axhline(tc.threshold, color="gray", ls="--", lw=0.8)
            ax.set_title(f"{tc.environment}-{variant}: {MODEL_LABELS[model]}")
            ax.set_xlabel("frames on the test goals")
            ax.set_ylabel("greedy test-goal reached")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        fig.savefig(root / f"curves_{variant}.png", dpi=110)
        plt.close(fig)


def transfer_benchmark(tc: TransferBenchmarkConfig) -> Path:
    """Runs every cell, writes the table, CSVs and curves; returns the table's path.

    Examples:
        A tiny benchmark (one seed, a few thousand frames, a few seconds on a CPU):

        >>> import tempfile
        >>> tc = TransferBenchmarkConfig(
        ...     output_dir=tempfile.mkdtemp(), seeds=[0], variants=["hard"],
        ...     models=["second_order"], modes=["finetune"], scratch=False,
        ...     dqn_control=False, workers=1, train_frames=2048,
        ...     train_annealing_frames=1024, transfer_frames=1024, annealing_frames=512,
        ...     init_random_frames=256, eval_interval=512,
        ...     overrides={"collector.init_random_frames": 256, "collector.frames_per_batch": 256,
        ...                "env.num_envs": 16, "optim.updates_per_batch": 2, "eval.steps": 30},
        ... )
        >>> table = transfer_benchmark(tc)  # doctest: +ELLIPSIS
        [torchrl-sosf] train second_order (beta=1.0, z=8) on axes-hard/train: 2,084 parameters; ...
        >>> [row.split(" | ")[2] for row in table.read_text().splitlines() if "| hard |" in row]
        ["the source's policy, zero-shot (0 frames)", 'transfer, mode=finetune (all)']
    """
    _validate(tc)
    root = Path(tc.output_dir)
    root.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rows = _run_all(tc, root)
    elapsed = time.perf_counter() - start
    rows.sort(key=lambda r: (r["variant"], r["model"], r["arm"], r["seed"]))
    fields = [k for k in rows[0] if k != "curve"] if rows else []
    with open(root / "cells.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        writer.writerows({k: r[k] for k in fields} for r in rows)
    with open(root / "curves.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", "model", "arm", "seed", "frames", "goal_reached", "return"])
        for r in rows:
            for point in r["curve"]:
                writer.writerow([r["variant"], r["model"], r["arm"], r["seed"], *point])
    _plot(tc, rows, root)
    table = root / "results.md"
    table.write_text("\n".join(_table(tc, rows, elapsed)) + "\n")
    (root / "transfer_benchmark_config.json").write_text(json.dumps(as_dict(tc), indent=2))
    return table
