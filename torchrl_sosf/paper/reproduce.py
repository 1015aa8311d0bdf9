"""Reproduction of the paper's Figure 3 table (Axes, Reacher): Random, Linear SF, Second-Order SF.

For every variant (easy, hard), model and seed: train on the train goals, then
transfer to the test goals (Appendix E); the uniform-random baseline is rolled out
on both goal sets. Writes, under ``output_dir``:

* ``results.md``: the table in the paper's layout (one environment), ours (mean +- std over seeds)
  beside the paper's figure in every cell, plus the parameter counts;
* ``curves_<variant>_<phase>.png``: learning curves (mean line, std shading);
* ``curves.csv``: the per-seed metrics the curves are drawn from;
* ``cells.csv``: one row per (variant, model, phase, seed): its score, goal-reached
  rate and return per episode, for the eps-greedy training window and the greedy
  evaluation, and (Axes) ``start_abs_q``, the mean ``max_a |Q|`` at the 3x3 start cells;
* ``runs/<cell>/``: each run's resolved ``config.yaml``, ``summary.json``,
  ``metrics.csv`` and checkpoint, so any cell can be re-run alone with
  ``python examples/train.py --config-path <abs run dir> --config-name config``.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import statistics
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from torchrl_sosf.envs.axes import VARIANTS
from torchrl_sosf.experiments.config import (
    LOSS_SETUPS,
    AxesEnvConfig,
    ConfigError,
    TrainConfig,
    as_dict,
    env_config,
    loss_setup,
)

__all__ = ["ReproduceConfig", "PAPER", "PAPER_AXES", "PAPER_REACHER", "reproduce"]

# Figure 3 of the paper, Axes columns: (variant, phase) -> model -> score
PAPER_AXES: dict[tuple[str, str], dict[str, float]] = {
    ("easy", "train"): {"random": -3.43, "linear": -1.28, "second_order": -1.30},
    ("easy", "transfer"): {"random": -3.43, "linear": -1.29, "second_order": -1.45},
    ("hard", "train"): {"random": -3.43, "linear": -1.58, "second_order": -1.33},
    ("hard", "transfer"): {"random": -3.43, "linear": -1.60, "second_order": -1.31},
}
# Reacher columns. Returns per episode (sum of -distance in metres), not per-step means:
# the scripted greedy reach scores -6.4 per episode here, the paper's easy runs -6.3.
PAPER_REACHER: dict[tuple[str, str], dict[str, float]] = {
    ("easy", "train"): {"random": -78.48, "linear": -6.29, "second_order": -6.31},
    ("easy", "transfer"): {"random": -78.48, "linear": -6.25, "second_order": -6.33},
    ("hard", "train"): {"random": -78.48, "linear": -10.25, "second_order": -6.87},
    ("hard", "transfer"): {"random": -78.48, "linear": -10.15, "second_order": -7.29},
}
PAPER = {"axes": PAPER_AXES, "reacher": PAPER_REACHER}
# the paper's parameter counts, (linear, second-order)
PAPER_PARAMETERS = {"axes": (5_704, 2_100), "reacher": (16_710, 7_318)}
# what a cell's score is: (metrics.csv column, RunResult attribute, description)
SCORES = {
    "axes": (
        "train/reward_per_step",
        "score",
        "Mean reward per step over the last 1000 steps",
    ),
    "reacher": (
        "train/episode_return",
        "episode_return",
        "Mean return per episode (the sum of -distance in metres over the episode) of the "
        "episodes that ended in the last 1000 steps of each training env",
    ),
}
ENV_LABELS = {"axes": "Axes", "reacher": "Reacher"}
MODEL_LABELS = {"random": "Random", "linear": "Linear SF", "second_order": "Second-Order SF"}
MODELS = {
    "linear": {"name": "linear", "beta": 0.0, "feature_dim": 24},
    "second_order": {"name": "second_order", "beta": 1.0, "feature_dim": 8},
}


@dataclass
class ReproduceConfig:
    """What to run; ``preset=fast`` shrinks everything for CI."""

    environment: str = "axes"  # axes | reacher (`env` is a Hydra config group of train.py)
    # not committed; the results under docs/results/ are written with an explicit
    # output_dir=docs/results/<env> (docs/results/axes/README.md)
    output_dir: str = "runs/reproduce_axes"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    models: list[str] = field(default_factory=lambda: ["linear", "second_order"])
    workers: int = 2  # parallel runs (each single-threaded)
    train_frames: int = 300_000
    transfer_frames: int = 250_000
    train_annealing_frames: int = 250_000  # Appendix D
    transfer_annealing_frames: int = 200_000  # Appendix E
    random_steps: int = 2_000  # per env, for the random baseline
    # the learning set-up of every run (config.LOSS_SETUPS): sf_dqn, as train.py's default,
    # or paper (Section 3.2's routing); ``overrides`` below apply after it
    loss: str = "sf_dqn"
    # any TrainConfig field, as dotted overrides applied to every run
    overrides: dict[str, Any] = field(default_factory=dict)
    # per variant, dotted overrides applied after ``overrides`` (e.g. easy's task-id model)
    variant_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    progress: bool = True
    # "train": run every chain; "reuse": a chain whose train and transfer runs finished
    # (their summary.json under output_dir/runs) is read back, not re-run; "collect": read
    # back the finished chains, leave the others out (results.md names them)
    runs: str = "train"


RUN_MODES = ("train", "reuse", "collect")


def _base_config(
    rc: ReproduceConfig, variant: str, model: str, seed: int, out: Path
) -> TrainConfig:
    from omegaconf import OmegaConf

    cfg = OmegaConf.structured(TrainConfig(env=env_config(rc.environment)))
    cfg.env.variant = variant
    for k, v in MODELS[model].items():
        cfg.model[k] = v
    for key, value in LOSS_SETUPS[rc.loss].items():
        OmegaConf.update(cfg, key, value, merge=False)
    cfg.seed = seed
    cfg.logger.backend = "none"
    cfg.output_dir = str(out)
    for key, value in [*rc.overrides.items(), *rc.variant_overrides.get(variant, {}).items()]:
        OmegaConf.update(cfg, key, value, merge=False)
    return OmegaConf.to_object(cfg)


def _finished(run_dir: Path, frames: int) -> dict[str, Any] | None:
    """The summary of a run under ``run_dir`` that reached ``frames`` (None: not finished)."""
    path = run_dir / "summary.json"
    if not (path.is_file() and (run_dir / "checkpoint.pt").is_file()):
        return None
    summary = json.loads(path.read_text())
    return summary if summary.get("frames", 0) >= frames else None


def _read_back(summary: dict[str, Any], run_dir: Path):
    """A finished run's :class:`RunResult`, from its ``summary.json``."""
    from torchrl_sosf.experiments.loop import RunResult

    return RunResult(
        output_dir=run_dir,
        score=summary["score_reward_per_step_last_window"],
        eval_score=summary["eval_reward_per_step"],
        frames=summary["frames"],
        num_parameters=summary["num_parameters"],
        checkpoint=run_dir / "checkpoint.pt",
        metrics=run_dir / "metrics.csv",
        episode_return=summary["episode_return_last_window"],
        eval_episode_return=summary["eval_episode_return"],
        goal_reached=summary["goal_reached_last_window"],
        eval_goal_reached=summary["eval_goal_reached"],
    )


def _reused_chain(rc: ReproduceConfig, variant, model, seed, root: Path) -> list | None:
    """``runs=reuse|collect``: the two rows of a finished chain, read back (None: unfinished)."""
    from torchrl_sosf.experiments.config import ModelConfig

    rows = []
    for phase, frames in (("train", rc.train_frames), ("transfer", rc.transfer_frames)):
        run_dir = root / "runs" / f"{variant}_{model}_seed{seed}_{phase}"
        summary = _finished(run_dir, frames)
        if summary is None:
            return None
        cfg = _base_config(rc, variant, model, seed, run_dir)
        if not _same_setup(run_dir, cfg):  # trained with another loss set-up: run it again
            return None
        cfg.model = ModelConfig(**summary["model"])  # what the run used
        if isinstance(cfg.env, AxesEnvConfig):  # an Axes option
            cfg.env.observation = summary["env"].get("observation", cfg.env.observation)
        if phase == "transfer":
            cfg.mode, cfg.env.goals = "transfer", "test"
        rows.append(
            _row(variant, model, phase, seed, _read_back(summary, run_dir), rc.environment, cfg)
        )
    return rows


def _same_setup(run_dir: Path, cfg: TrainConfig) -> bool:
    """Whether the run in ``run_dir`` was trained with ``cfg``'s loss set-up (the fields of
    :data:`LOSS_SETUPS`; a config.yaml written before a field existed has its default)."""
    from omegaconf import OmegaConf

    from torchrl_sosf.experiments.config import flatten_config, settings

    saved = flatten_config(OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")))
    wanted = flatten_config(as_dict(cfg))
    specs = settings()
    fields = {key for setup in LOSS_SETUPS.values() for key in setup}
    return all(saved.get(key, specs[key].default) == wanted[key] for key in fields)


def _run_chain(args: tuple) -> list[dict[str, Any]]:
    """Trains one (variant, model, seed) then transfers it; returns two result rows."""
    rc, variant, model, seed, slot, root = args
    from torchrl_sosf.experiments.loop import run

    torch.set_num_threads(1)
    if rc.runs != "train":
        reused = _reused_chain(rc, variant, model, seed, root)
        if reused is not None or rc.runs == "collect":
            return reused or []
    rows = []
    train_dir = root / "runs" / f"{variant}_{model}_seed{seed}_train"
    cfg = _base_config(rc, variant, model, seed, train_dir)
    cfg.collector.total_frames = rc.train_frames
    cfg.exploration.annealing_frames = rc.train_annealing_frames
    cfg.progress = rc.progress
    cfg.progress_position = slot + 1
    result = run(cfg)
    rows.append(_row(variant, model, "train", seed, result, rc.environment, cfg))

    transfer_dir = root / "runs" / f"{variant}_{model}_seed{seed}_transfer"
    tcfg = _base_config(rc, variant, model, seed, transfer_dir)
    tcfg.mode = "transfer"
    tcfg.env.goals = "test"
    tcfg.transfer.checkpoint = str(result.checkpoint)
    tcfg.collector.total_frames = rc.transfer_frames
    tcfg.exploration.annealing_frames = rc.transfer_annealing_frames
    tcfg.progress = rc.progress
    tcfg.progress_position = slot + 1
    rows.append(_row(variant, model, "transfer", seed, run(tcfg), rc.environment, tcfg))
    return rows


# the columns of cells.csv
CELL_FIELDS = [
    "variant",
    "model",
    "phase",
    "seed",
    "score",
    "eval_score",
    "goal_reached",  # eps-greedy training window: fraction of episodes ending at the goal
    "eval_goal_reached",  # greedy evaluation
    "episode_return",
    "eval_episode_return",
    "start_abs_q",  # Axes: mean over start cells and goals of max_a |Q| (nan: not measured)
    "num_parameters",
    "run_dir",
]


def _row(variant, model, phase, seed, result, env: str = "axes", cfg=None) -> dict[str, Any]:
    episodic = SCORES[env][1] == "episode_return"
    return {
        "variant": variant,
        "model": model,
        "phase": phase,
        "seed": seed,
        "score": getattr(result, SCORES[env][1]),
        "eval_score": result.eval_episode_return if episodic else result.eval_score,
        "goal_reached": result.goal_reached,
        "eval_goal_reached": result.eval_goal_reached,
        "episode_return": result.episode_return,
        "eval_episode_return": result.eval_episode_return,
        "start_abs_q": _start_abs_q(cfg, result.checkpoint) if cfg is not None else math.nan,
        "num_parameters": result.num_parameters,
        "run_dir": str(result.output_dir),
    }


@torch.no_grad()
def _start_abs_q(cfg: TrainConfig, checkpoint: Path) -> float:
    """Mean over the 9 start cells and the goals of ``cfg.env.goals`` of ``max_a |Q(s, a)|``.

    Axes only (``nan`` elsewhere): the value scale a greedy policy sees where every
    episode begins. A policy that reaches its goal in ``n`` steps has ``|Q|`` of order
    ``n`` times the mean distance; one that never terminates about ``d / (1 - gamma)``.
    """
    if cfg.env.name != "axes":
        return math.nan
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.checkpoint import load_checkpoint

    env = builders.make_env(cfg.env, num_envs=1, seed=0)
    model = builders.make_model(cfg, env)
    if cfg.mode == "transfer" and model.num_policies is not None:
        builders.make_loss(cfg, model, env=env)  # the test goals' reward rows, as in the run
    model.load_state_dict(load_checkpoint(checkpoint)["model"])
    actor = builders.make_actor(cfg, model)  # GPI over the training policies (multi-task)
    goals = env.train_goal_ids if cfg.env.goals == "train" else env.test_goal_ids
    cells = torch.tensor([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=torch.float32)
    values = []
    for g in goals.tolist():
        td = env.reset(goal_id=g)
        for c in cells:
            td["position"] = (c * env.step_size).unsqueeze(0)
            td["observation"] = env.observe(td["position"], td["goal_id"])
            values.append(actor(td.clone())["action_value"].abs().max().item())
    env.close()
    return statistics.fmean(values)


def _random_baseline(rc: ReproduceConfig, variant: str, goals: str, seed: int, root: Path):
    """Uniform-random policy: its score over the whole rollout, a curve of the
    1000-step windows for the plots, its goal-reached rate and return per episode."""
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.episodes import EpisodeReturns

    cfg = _base_config(rc, variant, "linear", seed, root)
    cfg.env.goals = goals
    env = builders.make_env(cfg.env, seed=seed)
    torch.manual_seed(seed)
    rollout = env.rollout(rc.random_steps, break_when_any_done=False)  # [num_envs, T]
    env.close()
    window, per_batch = cfg.metric_window, cfg.collector.frames_per_batch
    steps_per_batch = max(1, per_batch // cfg.env.num_envs)
    if SCORES[rc.environment][1] == "episode_return":
        # every finished episode of the rollout, and the windowed mean batch by batch
        score = EpisodeReturns(window=rollout.numel())
        score.update(rollout)
        curve, tracker = [], EpisodeReturns(window=window)
        for i, chunk in enumerate(rollout.split(steps_per_batch, dim=1)):
            tracker.update(chunk)
            curve.append((min((i + 1) * per_batch, rollout.numel()), tracker.mean()))
        return score.mean(), curve, score.goal_rate(), score.mean()
    episodes = EpisodeReturns(window=rollout.numel())
    episodes.update(rollout)
    rewards = rollout["next", "reward"].squeeze(-1).transpose(0, 1).reshape(-1)  # time-major
    # the policy is stationary, so average every step (random_steps x num_envs of them):
    # the last-1000-step window alone swings by +-0.3 between seeds
    score = rewards.mean().item()
    curve = [
        (
            min((i + 1) * per_batch, len(rewards)),
            rewards[max(0, (i + 1) * per_batch - window) : (i + 1) * per_batch].mean().item(),
        )
        for i in range(math.ceil(len(rewards) / per_batch))
    ]
    return score, curve, episodes.goal_rate(), episodes.mean()


def _read_curve(run_dir: str, column: str) -> list[tuple[int, float]]:
    with open(Path(run_dir) / "metrics.csv") as f:
        return [(int(r["frames"]), float(r[column])) for r in csv.DictReader(f)]


def _mean_std(values: list[float]) -> tuple[float, float]:
    mean = statistics.fmean(values)
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return mean, std


def _plot(
    curves, variant, phase, path: Path, random_score: float | None, env: str = "axes"
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 4))
    for model, per_seed in curves.items():
        frames = np.array([f for f, _ in per_seed[0]])
        n = min(len(c) for c in per_seed)
        values = np.array([[v for _, v in c[:n]] for c in per_seed])
        mean, std = values.mean(0), values.std(0, ddof=1) if len(per_seed) > 1 else 0 * values[0]
        ax.plot(frames[:n], mean, label=f"{MODEL_LABELS[model]} ({len(per_seed)} seeds)")
        ax.fill_between(frames[:n], mean - std, mean + std, alpha=0.25)
    if random_score is not None:
        ax.axhline(random_score, color="gray", ls="--", label="Random")
    ax.set_xlabel("frames")
    ax.set_ylabel(
        "mean return per episode (last 1000 steps of each env)"
        if SCORES[env][1] == "episode_return"
        else "mean reward per step (last 1000 steps)"
    )
    ax.set_title(f"{ENV_LABELS[env]}-{variant}, {phase}")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _checks(scores, elapsed: float, env: str = "axes", greedy_goal=None) -> list[str]:
    """The issue's acceptance checks, each PASS / FAIL with the numbers behind it.

    Axes: the reproduction issue's thresholds. Reacher: the paper's claims at the same
    relative tolerance (0.15 / 1.3, about 12 %), then the Reacher issue's success target,
    a greedy policy that reaches the train goals in >= 80 % of episodes (``greedy_goal``:
    the greedy evaluation's goal-reached rates per cell)."""
    ms = {k: _mean_std(v) for k, v in scores.items() if v}
    paper = PAPER[env]
    if env == "reacher":
        return _relative_checks(ms, paper, elapsed, greedy_goal or {})
    out, add = _check_table("Checks (the reproduction issue's criteria):")
    for phase in ("train", "transfer"):
        so = ms.get(("hard", phase, "second_order"))
        if so:
            add(f"Second-Order SF, hard {phase}: mean >= -1.45", f"{so[0]:.3f}", so[0] >= -1.45)
        _beats_linear(ms, phase, add, digits=3)
    for model in ("linear", "second_order"):
        for phase in ("train", "transfer"):
            ours = ms.get(("easy", phase, model))
            if ours:
                ref = paper[("easy", phase)][model]
                add(
                    f"{MODEL_LABELS[model]}, easy {phase}: within 0.15 of {ref:.2f}",
                    f"{ours[0]:.3f}",
                    abs(ours[0] - ref) <= 0.15,
                )
    for (variant, phase, model), (mean, _) in sorted(ms.items()):
        if model == "random":
            add(
                f"Random, {variant} {phase}: within 0.1 of -3.43",
                f"{mean:.3f}",
                abs(mean + 3.43) <= 0.1,
            )
    if not math.isnan(elapsed):  # nan: runs=reuse|collect, the runs' wall time is unknown
        add("Wall time < 60 min (goal < 20)", f"{elapsed / 60:.1f} min", elapsed < 3600)
    return out


def _check_table(title: str):
    """The header of a checks table and ``add(name, detail, ok)``, which appends a row."""
    out = ["", title, "", "| Check | Ours | Result |", "|---|---|---|"]

    def add(name: str, detail: str, ok: bool) -> None:
        out.append(f"| {name} | {detail} | {'PASS' if ok else 'FAIL'} |")

    return out, add


def _beats_linear(ms, phase: str, add, digits: int) -> None:
    """The row "Second-Order beats Linear SF, hard ``phase``, by > max std" (both measured)."""
    so, lin = ms.get(("hard", phase, "second_order")), ms.get(("hard", phase, "linear"))
    if so and lin:
        margin = max(so[1], lin[1])
        add(
            f"Second-Order beats Linear SF, hard {phase}, by > max std",
            f"{so[0] - lin[0]:+.{digits}f} vs {margin:.{digits}f}",
            so[0] - lin[0] > margin,
        )


def _relative_checks(ms, paper, elapsed: float, greedy_goal, tolerance: float = 0.12) -> list[str]:
    out, add = _check_table(
        f"Checks (the paper's claims, each within {tolerance:.0%} of its figure):"
    )
    for phase in ("train", "transfer"):
        _beats_linear(ms, phase, add, digits=2)
    for (variant, phase, model), (mean, _) in sorted(ms.items()):
        ref = paper[(variant, phase)][model]
        add(
            f"{MODEL_LABELS[model]}, {variant} {phase}: within {tolerance:.0%} of {ref:.2f}",
            f"{mean:.2f}",
            abs(mean - ref) <= tolerance * abs(ref),
        )
    for (variant, phase, model), rates in sorted(greedy_goal.items()):
        rates = [r for r in rates if not math.isnan(r)]
        if phase == "train" and model != "random" and rates:
            add(
                f"{MODEL_LABELS[model]}, {variant} train: greedy goal reached >= 80 % (every seed)",
                ", ".join(f"{100 * r:.0f} %" for r in rates),
                min(rates) >= 0.8,
            )
    if not math.isnan(elapsed):  # nan: runs=reuse|collect, the runs' wall time is unknown
        add("Wall time < 60 min", f"{elapsed / 60:.1f} min", elapsed < 3600)
    return out


def _validate(rc: ReproduceConfig) -> None:
    if rc.environment not in PAPER:
        raise ConfigError(f"environment must be one of {tuple(PAPER)}, got {rc.environment!r}")
    for name, allowed in (("variants", VARIANTS), ("models", tuple(MODELS))):
        bad = [v for v in getattr(rc, name) if v not in allowed]
        if bad or not getattr(rc, name):
            raise ConfigError(
                f"{name} must be a non-empty list of {allowed}, got {getattr(rc, name)!r}"
            )
    loss_setup(rc.loss)  # a named error for an unknown set-up
    if rc.runs not in RUN_MODES:
        raise ConfigError(
            f"runs must be one of {RUN_MODES}, got {rc.runs!r} (reuse: finished chains are "
            "read back from output_dir/runs)"
        )
    bad = [v for v in rc.variant_overrides if v not in VARIANTS]
    if bad:
        raise ConfigError(
            f"variant_overrides keys must be variants {VARIANTS}, got {bad!r} "
            "(e.g. variant_overrides: {easy: {model.num_policies: 4}})"
        )


def _random_rows(rc: ReproduceConfig, root: Path) -> tuple[list[dict], dict]:
    """The uniform-random baseline of every (variant, phase, seed): rows and curves."""
    rows: list[dict[str, Any]] = []
    curves: dict[tuple[str, str], list] = {}
    for v in rc.variants:
        for phase, goals in (("train", "train"), ("transfer", "test")):
            for s in rc.seeds:
                score, curve, goal, ret = _random_baseline(rc, v, goals, s, root)
                rows.append(
                    {
                        "variant": v,
                        "model": "random",
                        "phase": phase,
                        "seed": s,
                        "score": score,
                        "eval_score": score,
                        "goal_reached": goal,
                        "eval_goal_reached": goal,
                        "episode_return": ret,
                        "eval_episode_return": ret,
                        "start_abs_q": math.nan,
                        "num_parameters": 0,
                        "run_dir": "",
                    }
                )
                curves.setdefault((v, phase), []).append(curve)
    return rows, curves


def _run_chains(rc: ReproduceConfig, root: Path) -> tuple[list[dict], int]:
    """Every (variant, model, seed) train + transfer chain, ``rc.workers`` at a time."""
    chains = [(v, m, s) for v in rc.variants for m in rc.models for s in rc.seeds]
    workers = max(1, min(rc.workers, len(chains)))
    overall = tqdm(
        total=len(chains),
        desc="reproduction (train+transfer chains)",
        position=0,
        disable=not rc.progress,
        dynamic_ncols=True,
    )
    args = [(rc, v, m, s, i % workers, root) for i, (v, m, s) in enumerate(chains)]
    rows: list[dict[str, Any]] = []
    if workers == 1:
        for a in args:
            rows += _run_chain(a)
            overall.update(1)
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            for chain_rows in pool.imap_unordered(_run_chain, args):
                rows += chain_rows
                overall.update(1)
    overall.close()
    return rows, workers


def _write_cells_and_curves(rc: ReproduceConfig, root: Path, rows, random_curves) -> dict:
    """``cells.csv`` and ``curves.csv``; the per-model curves of each (variant, phase)."""
    rows.sort(key=lambda r: (r["variant"], r["phase"], r["model"], r["seed"]))
    with open(root / "cells.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CELL_FIELDS)
        w.writeheader()
        w.writerows(rows)
    curves: dict[tuple[str, str], dict[str, list]] = defaultdict(lambda: defaultdict(list))
    with open(root / "curves.csv", "w", newline="") as f:
        w = csv.writer(f)
        value_name = (
            "episode_return_last1000"
            if SCORES[rc.environment][1] == "episode_return"
            else "reward_per_step_last1000"
        )
        w.writerow(["variant", "model", "phase", "seed", "frames", value_name])
        for r in rows:
            curve = (
                _read_curve(r["run_dir"], SCORES[rc.environment][0])
                if r["model"] != "random"
                else random_curves[(r["variant"], r["phase"])][rc.seeds.index(r["seed"])]
            )
            if r["model"] != "random":
                curves[(r["variant"], r["phase"])][r["model"]].append(curve)
            for frames, value in curve:
                w.writerow(
                    [r["variant"], r["model"], r["phase"], r["seed"], frames, f"{value:.5f}"]
                )
    return curves


def _by_cell(rows, key: str) -> dict[tuple[str, str, str], list[float]]:
    out: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    for r in rows:
        out[(r["variant"], r["phase"], r["model"])].append(r[key])
    return out


def _fmt_rate(values: list[float]) -> str:
    """A goal-reached rate over seeds, in percent (``-`` if no episode ended)."""
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "-"
    mean, std = _mean_std(values)
    return f"{100 * mean:.0f} +- {100 * std:.0f} %"


def _fmt(values: list[float], digits: int = 2) -> str:
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "-"
    mean, std = _mean_std(values)
    return f"{mean:.{digits}f} +- {std:.{digits}f}"


def _table_lines(rc: ReproduceConfig, rows, elapsed: float, workers: int) -> list[str]:
    """``results.md``: the score table beside the paper, the success metrics, checks."""
    env = rc.environment
    scores = _by_cell(rows, "score")
    goal = _by_cell(rows, "goal_reached")
    cols = [(v, p) for v in rc.variants for p in ("train", "transfer")]
    header = [
        "| Model | " + " | ".join(f"{v.capitalize()} {p}" for v, p in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    lines = [
        f"# {ENV_LABELS[env]}: reproduction of Figure 3",
        "",
        f"{SCORES[env][2]} (the paper's metric), mean +- std over seeds {rc.seeds}; "
        "paper's figure in brackets; then, in the same cell, the goal-reached rate of the "
        "same training episodes (eps-greedy; Random: its whole rollout).",
        "",
        *header,
    ]
    for model in ["random", *rc.models]:
        cells = []
        for v, p in cols:
            vals = scores.get((v, p, model))
            if not vals:
                cells.append("-")
                continue
            paper = PAPER[env][(v, p)][model]
            cells.append(f"{_fmt(vals)} ({paper:.2f}), goal {_fmt_rate(goal[(v, p, model)])}")
        lines.append(f"| {MODEL_LABELS[model]} | " + " | ".join(cells) + " |")
    metrics = [
        ("Goal-reached rate, training (eps-greedy, last 1000 steps)", "goal_reached", True),
        ("Goal-reached rate, greedy evaluation", "eval_goal_reached", True),
        ("Return per episode, training (eps-greedy, last 1000 steps)", "episode_return", False),
        ("Return per episode, greedy evaluation", "eval_episode_return", False),
        ("Mean max_a abs(Q) at the 9 start cells (over the goals)", "start_abs_q", False),
    ]
    if SCORES[env][1] != "episode_return":  # Reacher's eval_score is the return above
        metrics.insert(4, ("Reward per step, greedy evaluation", "eval_score", False))
    for title, key, rate in metrics:
        by = _by_cell(rows, key)
        if all(math.isnan(v) for values in by.values() for v in values):
            continue  # measured on another env only (start_abs_q: Axes)
        lines += ["", f"{title}:", "", *header]
        for model in ["random", *rc.models]:
            fmt = _fmt_rate if rate else _fmt
            cells = [fmt(by.get((v, p, model), [])) for v, p in cols]
            lines.append(f"| {MODEL_LABELS[model]} | " + " | ".join(cells) + " |")
    params = {(r["variant"], r["model"]): r["num_parameters"] for r in rows}
    lines += [
        "",
        f"Parameters (ours; the paper reports {PAPER_PARAMETERS[env][1]:,} second-order "
        f"and {PAPER_PARAMETERS[env][0]:,} linear):",
        "",
        "| Model | " + " | ".join(f"{ENV_LABELS[env]}-{v}" for v in rc.variants) + " |",
        "|---|" + "---|" * len(rc.variants),
    ]
    for model in rc.models:
        lines.append(
            f"| {MODEL_LABELS[model]} | "
            + " | ".join(f"{params.get((v, model), 0):,}" for v in rc.variants)
            + " |"
        )
    timed = elapsed if rc.runs == "train" else math.nan  # read-back runs: not this call's
    lines += _checks(scores, timed, env, _by_cell(rows, "eval_goal_reached"))
    done = {(r["variant"], r["model"], r["seed"]) for r in rows if r["model"] != "random"}
    missing = [
        f"{v} {MODEL_LABELS[m]} seed {s}"
        for v in rc.variants
        for m in rc.models
        for s in rc.seeds
        if (v, m, s) not in done
    ]
    if missing:  # runs=collect: the chains that had not finished
        lines += ["", f"Not finished, left out of every mean above: {', '.join(missing)}."]
    if rc.runs != "train":
        lines += [
            "",
            f"runs={rc.runs}: finished chains were read back from {rc.output_dir}/runs; the "
            "wall time below is this call's, not the runs'.",
        ]
    own, counted = _runs_wall_time(rows)
    lines += [
        "",
        f"Wall time: {elapsed / 60:.1f} min with {workers} worker(s); "
        f"{rc.train_frames:,} training and {rc.transfer_frames:,} transfer frames per run. "
        f"The runs' own wall times (summary.json) sum to {own / 60:.1f} min over {counted} "
        "runs, whichever call trained them.",
        "",
        "Curves: " + ", ".join(f"[{v} {p}](curves_{v}_{p}.png)" for v, p in cols),
        "",
    ]
    return lines


def _runs_wall_time(rows) -> tuple[float, int]:
    """The summed ``wall_time_s`` of the rows' runs (their summary.json) and how many."""
    total, counted = 0.0, 0
    for r in rows:
        summary = Path(r.get("run_dir") or "") / "summary.json"
        if r["model"] != "random" and summary.is_file():
            total += json.loads(summary.read_text()).get("wall_time_s", 0.0)
            counted += 1
    return total, counted


def reproduce(rc: ReproduceConfig) -> Path:
    """Runs every cell and writes the table, curves and raw metrics; returns the table path."""
    _validate(rc)
    root = Path(rc.output_dir)
    root.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rows, random_curves = _random_rows(rc, root)
    chain_rows, workers = _run_chains(rc, root)
    rows += chain_rows
    elapsed = time.perf_counter() - start
    curves = _write_cells_and_curves(rc, root, rows, random_curves)
    scores = _by_cell(rows, "score")
    for (v, phase), per_model in curves.items():
        random_score = _mean_std(scores[(v, phase, "random")])[0]
        _plot(per_model, v, phase, root / f"curves_{v}_{phase}.png", random_score, rc.environment)
    table = root / "results.md"
    table.write_text("\n".join(_table_lines(rc, rows, elapsed, workers)))
    (root / "reproduce_config.json").write_text(json.dumps(as_dict(rc), indent=2))
    return table
