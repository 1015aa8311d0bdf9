"""Figure 5: does Lambda capture the stochastic region of half-random Axes?

    python examples/lambda_map.py                 # 200k frames, both runs -> docs/results/lambda
    python examples/lambda_map.py preset=fast     # a small smoke run
    python examples/lambda_map.py random_prob=1.0 seeds=[1]

Trains a Second-Order SF model on half-random Axes (``env.random_region="x>0"``:
for x > 0 an action is replaced by a uniformly random one with probability
``random_prob``) and, as a control, the same model on deterministic Axes. Then it
evaluates the learned Lambda over a grid of the whole state space (hard variant:
observation = agent (x, y) and goal (x, y), one row of panels per train goal) and
writes, under ``output_dir``:

* ``lambda_map_<run>_entry<i>.png`` for every diagonal entry i of Lambda and run
  ``half_random`` / ``deterministic``: the max over actions, then one panel per action;
* ``lambda_score.md`` / ``lambda_score.csv`` / ``lambda_map.json``: for every entry,
  the stochastic-region score: the occupancy variance of feature i,
  ``C_ii = (1 - gamma) Lambda_ii - (1 - gamma)^2 psi_i^2`` (greedy action), averaged
  over x > 0 minus averaged over x < 0, in units of its standard deviation over the
  grid; half-random against the deterministic control.

Run folders go under ``runs_dir`` (not committed). Configs: examples/paper_configs/lambda_map/.
"""

from __future__ import annotations

import csv
import json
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

RUNS = ("half_random", "deterministic")


@dataclass
class LambdaMapConfig:
    output_dir: str = "docs/results/lambda"
    runs_dir: str = "runs/lambda_map"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # maps drawn for the first
    variant: str = "hard"  # easy | hard (the maps are drawn for both; hard is the paper's)
    random_prob: float = 0.5
    train_frames: int = 200_000
    annealing_frames: int = 150_000
    grid_cells: int = 6  # grid of (2 g + 1)^2 cells, x and y in [-g, g] steps
    inner_cells: int = 4  # second score on [-k, k]^2 only: the square of the train goals
    workers: int = 2
    reuse: bool = False  # reuse a run of runs_dir whose summary.json has the same frames
    overrides: dict[str, Any] = field(default_factory=dict)  # dotted TrainConfig keys
    progress: bool = False


ConfigStore.instance().store(name="lambda_map_schema", node=LambdaMapConfig)


def _train(args) -> dict[str, Any]:
    lc, name, seed, root = args
    import torch

    from torchrl_sosf.experiments.config import TrainConfig
    from torchrl_sosf.experiments.loop import run

    run_dir = root / f"seed{seed}" / name
    summary = run_dir / "summary.json"
    if lc.reuse and summary.is_file() and (run_dir / "checkpoint.pt").is_file():
        done = json.loads(summary.read_text())
        region = "x>0" if name == "half_random" else None
        same_env = done["env"].get("random_region") == region and (
            region is None or done["env"].get("random_prob") == lc.random_prob
        )
        if done["frames"] >= lc.train_frames and done["seed"] == seed and same_env:
            return {
                "run": name,
                "seed": seed,
                "checkpoint": str(run_dir / "checkpoint.pt"),
                "score": done["score_reward_per_step_last_window"],
                "eval_score": done["eval_reward_per_step"],
            }
    torch.set_num_threads(1)
    cfg = OmegaConf.structured(TrainConfig)
    cfg.env.variant = lc.variant
    if name == "half_random":
        cfg.env.random_region, cfg.env.random_prob = "x>0", lc.random_prob
    cfg.seed = seed
    cfg.collector.total_frames = lc.train_frames
    cfg.exploration.annealing_frames = lc.annealing_frames
    cfg.logger.backend = "none"
    cfg.progress = lc.progress
    cfg.output_dir = str(run_dir)
    for key, value in lc.overrides.items():
        OmegaConf.update(cfg, key, value, merge=False)
    result = run(OmegaConf.to_object(cfg))
    return {
        "run": name,
        "seed": seed,
        "checkpoint": str(result.checkpoint),
        "score": result.score,
        "eval_score": result.eval_score,
    }


def _pool_map(fn, jobs, workers):
    if workers <= 1:
        return [fn(j) for j in jobs]
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(fn, jobs, chunksize=1)


def evaluate_grid(checkpoint: str, grid_cells: int):
    """Model outputs on every lattice cell of ``[-g, g]^2`` for each train goal.

    Returns a dict of tensors: ``position`` [G, N, 2], ``psi`` [G, N, A, z],
    ``lambda`` [G, N, A, P], ``action_value`` [G, N, A] (G goals, N cells), plus
    ``goal_positions`` [G, 2] and ``gamma``.
    """
    import torch

    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.loop import load_checkpoint, to_config

    state = load_checkpoint(checkpoint)
    cfg = to_config(state["config"])
    cfg.env.random_region = None  # the grid is built by hand; the dynamics do not matter
    env = builders.make_env(cfg.env, num_envs=1, seed=0)
    model = builders.make_model(cfg, env)
    model.load_state_dict(state["model"])
    model.eval()
    cells = torch.arange(-grid_cells, grid_cells + 1, dtype=torch.float32)
    gx, gy = torch.meshgrid(cells, cells, indexing="xy")  # rows: y, columns: x
    position = torch.stack([gx.reshape(-1), gy.reshape(-1)], -1) * env.step_size
    goal_ids = env.train_goal_ids
    out = {k: [] for k in ("position", "psi", "lambda", "action_value")}
    with torch.no_grad():
        for goal in goal_ids.tolist():
            goal_id = torch.full((position.shape[0],), goal, dtype=torch.int64)
            # the env's own observation builder, at arbitrary positions
            obs, _ = env._observation(position.clone(), goal_id)
            from tensordict import TensorDict

            td = model(TensorDict({"observation": obs}, [obs.shape[0]]))
            out["position"].append(position)
            for k in ("psi", "lambda", "action_value"):
                out[k].append(td[k])
    res = {k: torch.stack(v) for k, v in out.items()}
    from torchrl_sosf.modules import VarianceBonusExploration

    with torch.no_grad():  # delta-method std of the per-step reward (docs/exploration.md)
        res["reward_std"] = VarianceBonusExploration(model, gamma=cfg.loss.gamma).reward_std(
            res["psi"], res["lambda"]
        )
    res["goal_positions"] = env.goal_positions[goal_ids]
    res["gamma"] = cfg.loss.gamma
    res["actions"] = env.ACTIONS
    res["side"] = 2 * grid_cells + 1
    return res


def region_scores(grid, within: float | None = None) -> dict[str, list[float]]:
    """Per diagonal entry: (mean over x > 0 - mean over x < 0) / std over the grid.

    ``variance``: occupancy variance C_ii of the greedy action (per entry);
    ``diag_max``: the plotted diag(Lambda), max over actions (per entry);
    ``trace``: tr(C) of the greedy action; ``reward_std``: the std of the per-step
    reward under the occupancy (greedy action), which does not depend on how the
    learned features are parametrised. ``within``: only cells with ``|x|, |y| <= within``.
    """
    from torchrl_sosf.modules import occupancy_covariance, packed_diagonal

    psi, lam, q = grid["psi"], grid["lambda"], grid["action_value"]
    best = q.argmax(-1)  # [G, N]
    _, cov = occupancy_covariance(psi, lam, grid["gamma"])  # [G, N, A, z, z]
    var = cov.diagonal(dim1=-2, dim2=-1)  # [G, N, A, z]
    var_greedy = var.gather(
        -2, best[..., None, None].expand(*best.shape, 1, var.shape[-1])
    ).squeeze(-2)
    diag_max = packed_diagonal(lam).amax(-2)  # [G, N, z]
    x = grid["position"][..., 0]
    keep = grid["position"].abs().amax(-1) <= (float("inf") if within is None else within + 1e-6)
    right, left = (x > 1e-6) & keep, (x < -1e-6) & keep

    def score(values):  # values [G, N, z]
        spread = values[keep].std(0).clamp_min(1e-12)
        return ((values[right].mean(0) - values[left].mean(0)) / spread).tolist()

    trace = var_greedy.sum(-1, keepdim=True)
    reward_std = grid["reward_std"].gather(-1, best.unsqueeze(-1))
    return {
        "variance": score(var_greedy),
        "diag_max": score(diag_max),
        "trace": score(trace)[0],
        "reward_std": score(reward_std)[0],
    }


def plot_entry(grid, entry: int, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_sosf.modules import packed_diagonal

    side = grid["side"]
    diag = packed_diagonal(grid["lambda"])[..., entry]  # [G, N, A]
    panels = [("max over actions", diag.amax(-1))] + [
        (name, diag[..., a]) for a, name in enumerate(grid["actions"])
    ]
    vmin, vmax = diag.min().item(), diag.max().item()
    half = (side // 2) * (grid["position"][0, 1, 0] - grid["position"][0, 0, 0]).item()
    step = 2 * half / (side - 1)
    extent = (-half - step / 2, half + step / 2, -half - step / 2, half + step / 2)
    n_goals = diag.shape[0]
    fig, axes = plt.subplots(
        n_goals, len(panels), figsize=(2.3 * len(panels), 2.2 * n_goals + 0.6), squeeze=False
    )
    for g in range(n_goals):
        for c, (name, values) in enumerate(panels):
            ax = axes[g, c]
            im = ax.imshow(
                values[g].reshape(side, side).numpy(),
                origin="lower",
                extent=extent,
                cmap="coolwarm",
                vmin=vmin,
                vmax=vmax,
            )
            ax.axvline(0, color="k", lw=0.8, ls="--")
            gx, gy = grid["goal_positions"][g].tolist()
            ax.plot([gx], [gy], marker="*", color="yellow", mec="k", ms=10, clip_on=True)
            ax.set_xlim(extent[:2])
            ax.set_ylim(extent[2:])
            ax.set_xticks([])
            ax.set_yticks([])
            if g == 0:
                ax.set_title(name, fontsize=9)
            if c == 0:
                ax.set_ylabel(f"goal ({gx:.2f}, {gy:.2f})", fontsize=8)
    fig.colorbar(im, ax=axes, shrink=0.6, label=f"Lambda[{entry},{entry}]")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _check(lc: LambdaMapConfig) -> None:
    """Refuses a bad setting by name before anything is trained."""
    from torchrl_sosf.experiments.config import ConfigError

    if not 0.0 < lc.random_prob <= 1.0:
        raise ConfigError(f"random_prob must be in (0, 1], got {lc.random_prob!r}")
    if lc.grid_cells < 1:
        raise ConfigError(f"grid_cells must be a positive integer, got {lc.grid_cells!r}")
    if not 1 <= lc.inner_cells <= lc.grid_cells:
        raise ConfigError(f"inner_cells must be in [1, grid_cells], got {lc.inner_cells!r}")
    if not lc.seeds:
        raise ConfigError("seeds must name at least one seed, got []")


def _score_run(t: dict[str, Any], lc: LambdaMapConfig, out: Path, maps: bool) -> list[dict]:
    """Evaluates a trained run on the grid: its maps (``maps``: the first seed's), its
    region scores (added to ``t``: ``scores``, ``inner_scores``) and its CSV rows."""
    grid = evaluate_grid(t["checkpoint"], lc.grid_cells)
    z = grid["psi"].shape[-1]
    if maps:
        label = (
            f"half-random (x > 0: p = {lc.random_prob:g})"
            if t["run"] == "half_random"
            else "deterministic control"
        )
        for i in range(z):
            plot_entry(
                grid,
                i,
                out / f"lambda_map_{t['run']}_entry{i}.png",
                f"diag(Lambda)[{i}] on Axes-{lc.variant}, {label}, seed {t['seed']}",
            )
    t["scores"] = s = region_scores(grid)
    step = (grid["position"][0, 1, 0] - grid["position"][0, 0, 0]).item()
    t["inner_scores"] = region_scores(grid, within=lc.inner_cells * step)
    rows = [
        {
            "run": t["run"],
            "seed": t["seed"],
            "entry": i,
            "variance_score": s["variance"][i],
            "diag_max_score": s["diag_max"][i],
        }
        for i in range(z)
    ]
    for key in ("trace", "reward_std"):
        for entry, scores in ((key, s), (f"inner_{key}", t["inner_scores"])):
            rows.append(
                {
                    "run": t["run"],
                    "seed": t["seed"],
                    "entry": entry,
                    "variance_score": scores[key],
                    "diag_max_score": "",
                }
            )
    return rows


# the rows of the mean +- std tables: key of _summary_values -> label
SUMMARY_KEYS = {
    "reward_std": "reward std sigma (the score)",
    "trace": "tr(C)",
    "max_entry": "max_i C_ii score",
    "mean_entry": "mean_i C_ii score",
}


def _pm(values) -> str:
    """``"+0.12 +- 0.03"``: mean and standard deviation over the seeds (0 for one seed)."""
    values = list(values)
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):+.2f} +- {std:.2f}"


def _summary_values(t: dict[str, Any], which: str = "scores") -> dict[str, float]:
    """A run's values for the rows of :data:`SUMMARY_KEYS` (``which``: ``scores`` on the
    whole grid, ``inner_scores`` on the inner square)."""
    s = t[which]
    return {
        "reward_std": s["reward_std"],
        "trace": s["trace"],
        "max_entry": max(s["variance"]),
        "mean_entry": statistics.fmean(s["variance"]),
    }


def _seed_table(by_run: dict[str, list[dict]], which: str) -> list[str]:
    """The mean +- std over seeds of each summary score, half-random against the control."""
    return [
        "| score | half-random | deterministic |",
        "|---|---:|---:|",
        *[
            f"| {label} | {_pm(_summary_values(t, which)[key] for t in by_run['half_random'])} | "
            f"{_pm(_summary_values(t, which)[key] for t in by_run['deterministic'])} |"
            for key, label in SUMMARY_KEYS.items()
        ],
    ]


def _report_lines(lc: LambdaMapConfig, trained: list[dict], seeds: list[int], wall: float):
    """The lines of ``lambda_score.md``, and the entry with the largest half-random score."""
    by_run = {name: [t for t in trained if t["run"] == name] for name in RUNS}
    first = {t["run"]: t for t in trained if t["seed"] == seeds[0]}
    hr, det = first["half_random"]["scores"], first["deterministic"]["scores"]
    best = max(range(len(hr["variance"])), key=lambda i: hr["variance"][i])
    lines = [
        f"# Lambda on half-random Axes-{lc.variant} (Figure 5)",
        "",
        f"`python examples/lambda_map.py {' '.join(sys.argv[1:])}`".replace(" `", "`"),
        "",
        f"Second-Order SF, seeds {seeds}, {lc.train_frames:,} training frames (epsilon "
        f"1 -> 0.1 over {lc.annealing_frames:,}), on half-random Axes (x > 0: action "
        f"replaced by a uniformly random one with p = {lc.random_prob:g}) and, with the same "
        "seed and settings, on deterministic Axes (the control).",
        "",
        "| run | seed | score (eps-greedy) | greedy eval |",
        "|---|---:|---:|---:|",
        *[
            f"| {t['run']} | {t['seed']} | {t['score']:.3f} | {t['eval_score']:.3f} |"
            for t in trained
        ],
        "",
        "## Stochastic-region scores",
        "",
        "Each score is (mean over the grid cells with x > 0) - (mean over x < 0), in units of "
        "the standard deviation over all cells, on the grid "
        f"[-{lc.grid_cells}, {lc.grid_cells}]^2 steps x the 4 train goals, for the greedy "
        "action. C = (1 - gamma) Lambda - (1 - gamma)^2 psi psi^T is the feature covariance "
        "under the discounted occupancy and sigma = sqrt(g^T C g), g = o + (A + A^T)(1 - gamma) "
        "psi, the std of the per-step reward under it (docs/exploration.md). sigma does not "
        "depend on the basis of the learned features, so its control value is ~0 by the "
        "mirror symmetry of the train goals; the per-entry scores do depend on it.",
        "",
        f"Mean +- std over seeds {seeds}:",
        "",
        *_seed_table(by_run, "scores"),
        "",
        f"The same on the inner square [-{lc.inner_cells}, {lc.inner_cells}]^2 steps (the "
        "square of the train goals, where the trained agent actually walks):",
        "",
        *_seed_table(by_run, "inner_scores"),
        "",
        f"Per diagonal entry, seed {seeds[0]} (the maps): score of C_ii, and in brackets of the "
        "plotted diag(Lambda), max over actions. Entries are not comparable across runs "
        "(each run learns its own features).",
        "",
        "| entry | half-random | deterministic |",
        "|---:|---:|---:|",
        *[
            f"| {i} | {hr['variance'][i]:+.2f} ({hr['diag_max'][i]:+.2f}) | "
            f"{det['variance'][i]:+.2f} ({det['diag_max'][i]:+.2f}) |"
            for i in range(len(hr["variance"]))
        ],
        "",
        f"Entry with the largest half-random score (seed {seeds[0]}): {best} "
        f"(`lambda_map_half_random_entry{best}.png`).",
        "",
        f"Wall time: {wall / 60:.1f} min ({lc.workers} worker processes"
        + (", reused runs" if lc.reuse else "")
        + ").",
        "",
    ]
    return lines, best


def main_impl(lc: LambdaMapConfig) -> Path:
    """Trains (or reuses) the runs, draws the first seed's maps and writes the score
    tables and ``lambda_map.json`` under ``lc.output_dir``; returns ``lambda_score.md``."""
    _check(lc)
    start = time.perf_counter()
    out = Path(lc.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    root = Path(lc.runs_dir) / lc.variant
    seeds = list(lc.seeds)
    jobs = [(lc, name, seed, root) for seed in seeds for name in RUNS]
    trained = _pool_map(_train, jobs, lc.workers)
    rows = [row for t in trained for row in _score_run(t, lc, out, maps=t["seed"] == seeds[0])]
    wall = time.perf_counter() - start

    with open(out / "lambda_score.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["run", "seed", "entry", "variance_score", "diag_max_score"])
        w.writeheader()
        w.writerows(rows)
    lines, best = _report_lines(lc, trained, seeds, wall)
    table = out / "lambda_score.md"
    table.write_text("\n".join(lines))
    (out / "lambda_map.json").write_text(
        json.dumps(
            {
                "config": OmegaConf.to_container(OmegaConf.structured(lc)),
                "runs": trained,
                "best_entry": best,
                "wall_time_s": wall,
            },
            indent=2,
        )
    )
    return table


@hydra.main(config_path="paper_configs/lambda_map", config_name="config", version_base="1.3")
def main(cfg) -> None:
    from torchrl_sosf.experiments.cli import table_from_cli

    table_from_cli(main_impl, OmegaConf.to_object(cfg))


if __name__ == "__main__":
    main()
