"""Figure 6: guided exploration with Lambda during transfer, against epsilon-greedy.

    python examples/exploration_transfer.py                 # Axes-hard, 3 seeds -> docs/results/lambda
    python examples/exploration_transfer.py preset=fast     # a small smoke run
    python examples/exploration_transfer.py env=reacher     # Reacher (needs the reacher extra)

For every seed, one Second-Order SF model is trained on the train goals (with
epsilon-greedy) and its checkpoint is reused by every exploration variant: each
transfers to the test goals (Appendix E: only o and A are re-learned) with
``exploration.kind`` = egreedy, lambda_uniform, lambda_gaussian, lambda_per_entry
or variance_bonus. Writes, under ``output_dir``:

* ``transfer_<env>.png``: mean +- std over seeds of the training reward per step
  (last-1000-step window, with exploration) and of the greedy evaluation;
* ``transfer_<env>.md``: table of area under the curve (mean of the windowed
  reward over the whole transfer) and final score, mean +- std over seeds;
* ``transfer_<env>_runs.csv`` (one row per run) and ``transfer_<env>_curves.csv``.

Run folders (checkpoints, metrics) go under ``runs_dir`` (default ``runs/``, not
committed). Configs: examples/paper_configs/exploration_transfer/.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from torchrl_sosf.experiments.config import EXPLORATION_KINDS

KINDS = EXPLORATION_KINDS  # the config's exploration.kind choices, from the library
LABELS = {
    "egreedy": "epsilon-greedy",
    "lambda_uniform": "Lambda noise, uniform",
    "lambda_gaussian": "Lambda noise, Gaussian",
    "lambda_per_entry": "Lambda noise, per entry",
    "variance_bonus": "variance bonus",
}
CONFIGS = Path(__file__).resolve().parent / "configs"
# the env=<name> group of train.py, except what this script sets per run (env, frames)
OWN_KEYS = (
    "env.name",
    "env.variant",
    "env.goals",
    "collector.total_frames",
    "exploration.annealing_frames",
)
# per env: train frames, train eps annealing, transfer frames, transfer exploration annealing.
# Axes: shorter than the paper (Appendix D/E: 300k + 250k, annealed over 250k / 200k) to fit
# the 2-core machine. Reacher: env=reacher's 200k / 75k (the learnable setting,
# docs/results/reacher), transfer 100k annealed over 50k, as preset=reacher of reproduce.py.
ENV_BUDGETS = {
    "axes": (200_000, 150_000, 150_000, 120_000),
    "reacher": (200_000, 75_000, 100_000, 50_000),
}
BUDGET_FIELDS = (
    "train_frames",
    "train_annealing_frames",
    "transfer_frames",
    "transfer_annealing_frames",
)


def env_settings(env: str) -> dict[str, Any]:
    """The dotted settings of ``examples/configs/env/<env>.yaml``, less :data:`OWN_KEYS`.

    Reacher's are the learnable setting (action repeat 3, centred observations with the
    mocap offset, no reconstruction, wider psi / Lambda pathways, the stock-DQN control's
    loop), so Figure 6 transfers from a model whose greedy policy reaches its goals.
    """
    from torchrl_sosf.experiments.config import flatten_config

    path = CONFIGS / "env" / f"{env}.yaml"
    group = OmegaConf.to_container(OmegaConf.load(path))
    group.pop("defaults", None)  # Hydra's defaults list (the schema; reacher: loss=paper)
    if not path.read_text().startswith("# @package _global_"):
        group = {"env": group}  # the group's own package
    return {k: v for k, v in flatten_config(group).items() if k not in OWN_KEYS}


@dataclass
class ExplorationTransferConfig:
    output_dir: str = "docs/results/lambda"
    runs_dir: str = "runs/exploration_transfer"
    env: str = "axes"  # axes | reacher
    variant: str = "hard"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    kinds: list[str] = field(default_factory=lambda: list(KINDS))
    # frame budgets; null: the env's (ENV_BUDGETS)
    train_frames: int | None = None
    train_annealing_frames: int | None = None
    transfer_frames: int | None = None
    transfer_annealing_frames: int | None = None
    workers: int = 2  # parallel runs, one thread each
    # the learning set-up of every run (config.LOSS_SETUPS: paper, the committed figure's, or
    # sf_dqn) and what the transfers re-learn (transfer.mode: reward, Appendix E; sf; finetune)
    loss: str = "paper"
    transfer_mode: str = "reward"
    overrides: dict[str, Any] = field(default_factory=dict)  # dotted TrainConfig keys, every run
    transfer_overrides: dict[str, Any] = field(default_factory=dict)  # transfer runs only
    progress: bool = False
    reuse: bool = False  # reuse runs of runs_dir whose summary.json has the same frames and seed


ConfigStore.instance().store(name="exploration_transfer_schema", node=ExplorationTransferConfig)


def _config(ec: ExplorationTransferConfig, seed: int, out: Path, extra: dict[str, Any]):
    from torchrl_sosf.experiments.config import TrainConfig, env_config

    cfg = OmegaConf.structured(TrainConfig(env=env_config(ec.env, variant=ec.variant)))
    cfg.seed = seed
    cfg.logger.backend = "none"
    cfg.progress = ec.progress
    cfg.output_dir = str(out)
    from torchrl_sosf.experiments.config import LOSS_SETUPS

    settings = {**LOSS_SETUPS[ec.loss], **env_settings(ec.env), **ec.overrides, **extra}
    for key, value in settings.items():
        OmegaConf.update(cfg, key, value, merge=False)
    return OmegaConf.to_object(cfg)


def _finished(ec, run_dir: Path, frames: int, seed: int) -> dict[str, Any] | None:
    """summary.json of a finished run with these frames and seed (``reuse=true``), else None."""
    summary = run_dir / "summary.json"
    if not (ec.reuse and summary.is_file() and (run_dir / "checkpoint.pt").is_file()):
        return None
    done = json.loads(summary.read_text())
    return done if done["frames"] >= frames and done["seed"] == seed else None


def _train(args) -> str:
    ec, seed, root = args
    import torch

    from torchrl_sosf.experiments.loop import run

    if _finished(ec, root / f"source_seed{seed}", ec.train_frames, seed):
        return str(root / f"source_seed{seed}" / "checkpoint.pt")
    torch.set_num_threads(1)
    cfg = _config(
        ec,
        seed,
        root / f"source_seed{seed}",
        {
            "collector.total_frames": ec.train_frames,
            "exploration.annealing_frames": ec.train_annealing_frames,
        },
    )
    return str(run(cfg).checkpoint)


def _transfer(args) -> dict[str, Any]:
    ec, seed, kind, checkpoint, root = args
    import torch

    from torchrl_sosf.experiments.loop import run

    run_dir = root / f"transfer_{kind}_seed{seed}"
    done = _finished(ec, run_dir, ec.transfer_frames, seed)
    torch.set_num_threads(1)
    cfg = _config(
        ec,
        seed,
        run_dir,
        {
            **ec.transfer_overrides,
            "mode": "transfer",
            "env.goals": "test",
            "transfer.checkpoint": checkpoint,
            "transfer.mode": ec.transfer_mode,
            "collector.total_frames": ec.transfer_frames,
            "exploration.annealing_frames": ec.transfer_annealing_frames,
            "exploration.kind": kind,
        },
    )
    if done is None:
        result = run(cfg)
        score, eval_score, metrics = result.score, result.eval_score, result.metrics
        success = (result.eval_goal_reached, result.eval_episode_return, result.goal_reached)
    else:
        score, eval_score = done["score_reward_per_step_last_window"], done["eval_reward_per_step"]
        metrics = run_dir / "metrics.csv"
        success = (
            done["eval_goal_reached"],
            done["eval_episode_return"],
            done["goal_reached_last_window"],
        )
    interval = cfg.eval.interval_frames
    with open(metrics, newline="") as f:
        rows = list(csv.DictReader(f))
    curve, last_eval = [], 0
    for r in rows:
        frames = int(r["frames"])
        # the loop repeats the last evaluation between evaluations: keep the fresh ones
        fresh = interval and (frames // interval > last_eval or r is rows[-1])
        last_eval = frames // interval if interval else 0
        ev = float(r["eval/reward_per_step"]) if fresh else float("nan")
        curve.append((frames, float(r["train/reward_per_step"]), ev))
    return {
        "kind": kind,
        "seed": seed,
        "auc": statistics.fmean(c[1] for c in curve),
        "final_score": score,
        "final_eval": eval_score,
        # success beside the per-step score: greedy goal-reached rate and return per
        # episode at the end, and the goal-reached rate of the last training window
        "final_eval_goal_reached": success[0],
        "final_eval_return": success[1],
        "final_goal_reached": success[2],
        "run_dir": str(run_dir),
        "curve": curve,
    }


def _pool_map(fn, jobs, workers):
    if workers <= 1:
        return [fn(j) for j in jobs]
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(fn, jobs, chunksize=1)


SUMMARY_FIELDS = (
    "auc",
    "final_score",
    "final_eval",
    "final_goal_reached",
    "final_eval_goal_reached",
    "final_eval_return",
)


def _mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if not math.isnan(v)]  # nan: no episode ended
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def _cell(field: str, mean: float, std: float) -> str:
    if math.isnan(mean):
        return "-"
    if "goal_reached" in field:
        return f"{100 * mean:.0f} +- {100 * std:.0f} %"
    return f"{mean:.3f} +- {std:.3f}"


def _plot(results, kinds, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for kind in kinds:
        runs = [r for r in results if r["kind"] == kind]
        frames = np.array([c[0] for c in runs[0]["curve"]])
        for ax, col, name in (
            (axes[0], 1, "training (with exploration)"),
            (axes[1], 2, "greedy evaluation"),
        ):
            ys = np.array([[c[col] for c in r["curve"]] for r in runs])
            keep = np.isfinite(ys).all(0)
            mean, std = ys.mean(0), ys.std(0)
            ax.plot(frames[keep], mean[keep], label=LABELS[kind], marker="o" if col == 2 else None)
            ax.fill_between(frames[keep], (mean - std)[keep], (mean + std)[keep], alpha=0.2)
            ax.set_title(name)
            ax.set_xlabel("transfer frames")
    axes[0].set_ylabel("mean reward per step")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _validate(ec: ExplorationTransferConfig) -> None:
    """Checks the config; fills the frame budgets left null with the env's (ENV_BUDGETS)."""
    from torchrl_sosf.experiments.config import ConfigError

    if ec.env not in ENV_BUDGETS:
        raise ConfigError(f"env must be one of {tuple(ENV_BUDGETS)}, got {ec.env!r}")
    for name, default in zip(BUDGET_FIELDS, ENV_BUDGETS[ec.env]):
        value = getattr(ec, name)
        if value is None:
            setattr(ec, name, default)
        elif not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} must be an integer >= 1 or null (the env's), got {value!r}")
    from torchrl_sosf.experiments.config import TRANSFER_MODES, loss_setup

    loss_setup(ec.loss)  # a named error for an unknown set-up
    if ec.transfer_mode not in TRANSFER_MODES:
        raise ConfigError(
            f"transfer_mode must be one of {TRANSFER_MODES}, got {ec.transfer_mode!r}"
        )
    bad = [k for k in ec.kinds if k not in KINDS]
    if bad or not ec.kinds:
        raise ConfigError(f"kinds must be a non-empty list of {KINDS}, got {list(ec.kinds)!r}")
    if not ec.seeds:
        raise ConfigError("seeds must name at least one seed, got []")


def main_impl(ec: ExplorationTransferConfig) -> Path:
    """Trains one source per seed, transfers it with every kind; returns the table's path."""
    _validate(ec)
    start = time.perf_counter()
    out = Path(ec.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    root = Path(ec.runs_dir) / f"{ec.env}-{ec.variant}"
    seeds = list(ec.seeds)
    checkpoints = _pool_map(_train, [(ec, s, root) for s in seeds], ec.workers)
    jobs = [(ec, s, k, ckpt, root) for s, ckpt in zip(seeds, checkpoints) for k in ec.kinds]
    results = _pool_map(_transfer, jobs, ec.workers)
    wall = time.perf_counter() - start

    tag = f"transfer_{ec.env}"
    eps_end = _config(ec, seeds[0], root, {}).exploration.eps_end
    with open(out / f"{tag}_runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["kind", "seed", *SUMMARY_FIELDS, "run_dir"])
        w.writeheader()
        for r in results:
            w.writerow({k: r[k] for k in w.fieldnames})
    with open(out / f"{tag}_curves.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kind", "seed", "frames", "train_reward_per_step", "eval_reward_per_step"])
        for r in results:
            for frames, train, ev in r["curve"]:
                w.writerow([r["kind"], r["seed"], frames, train, ev])
    _plot(
        results,
        ec.kinds,
        out / f"{tag}.png",
        f"Transfer to the test goals, {ec.env}-{ec.variant}, seeds {seeds} (mean +- std)",
    )

    lines = [
        f"# Guided exploration during transfer: {ec.env}-{ec.variant}",
        "",
        f"`python examples/exploration_transfer.py {' '.join(sys.argv[1:])}`".replace(" `", "`"),
        "",
        f"Second-Order SF trained on the train goals for {ec.train_frames:,} frames "
        f"(epsilon 1 -> {eps_end} over {ec.train_annealing_frames:,}), one source model per seed "
        f"shared by all variants; transfer to the test goals for {ec.transfer_frames:,} "
        f"frames, exploration annealed over {ec.transfer_annealing_frames:,}. "
        f"Seeds {seeds}; mean +- std over seeds.",
        "",
        "AUC = mean over the transfer of the training reward per step (last-1000-step "
        "window, with exploration); final = that window at the end; final greedy = "
        "greedy evaluation at the end; then the success measures at the end: the "
        "goal-reached rate of the training window (with exploration) and of the greedy "
        "evaluation, and the greedy return per episode (- where no episode ended).",
        "",
        "| exploration | AUC | final | final greedy | goal reached, training | "
        "goal reached, greedy | greedy return per episode |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    summary = {}
    for kind in ec.kinds:
        runs = [r for r in results if r["kind"] == kind]
        cells = {k: _mean_std([r[k] for r in runs]) for k in SUMMARY_FIELDS}
        summary[kind] = {k: {"mean": m, "std": s} for k, (m, s) in cells.items()}
        lines.append(
            f"| {LABELS[kind]} (`{kind}`) | "
            + " | ".join(_cell(k, m, s) for k, (m, s) in cells.items())
            + " |"
        )
    lines += [
        "",
        f"Wall time: {wall / 60:.1f} min ({ec.workers} worker processes"
        + (", reused runs" if ec.reuse else "")
        + ").",
        "",
    ]
    table = out / f"{tag}.md"
    table.write_text("\n".join(lines))
    (out / f"{tag}.json").write_text(
        json.dumps(
            {
                "config": OmegaConf.to_container(OmegaConf.structured(ec)),
                "summary": summary,
                "wall_time_s": wall,
            },
            indent=2,
        )
    )
    return table


@hydra.main(
    config_path="paper_configs/exploration_transfer", config_name="config", version_base="1.3"
)
def main(cfg) -> None:
    from torchrl_sosf.experiments.cli import table_from_cli

    table_from_cli(main_impl, OmegaConf.to_object(cfg))


if __name__ == "__main__":
    main()
