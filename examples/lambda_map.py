"""Figure 5: does Lambda capture the stochastic region of half-random Axes?

    python examples/lambda_map.py                 # 200k frames, both runs -> docs/results/lambda
    python examples/lambda_map.py preset=fast     # a small smoke run
    python examples/lambda_map.py random_prob=1.0 seed=1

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

Run folders go under ``runs_dir`` (not committed). Configs: examples/configs/lambda_map/.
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
    seed: int = 0
    variant: str = "hard"  # easy | hard (the maps are drawn for both; hard is the paper's)
    random_prob: float = 0.5
    train_frames: int = 200_000
    annealing_frames: int = 150_000
    grid_cells: int = 6  # grid of (2 g + 1)^2 cells, x and y in [-g, g] steps
    workers: int = 2
    overrides: dict[str, Any] = field(default_factory=dict)  # dotted TrainConfig keys
    progress: bool = False


ConfigStore.instance().store(name="lambda_map_schema", node=LambdaMapConfig)


def _train(args) -> dict[str, Any]:
    lc, name, root = args
    import torch

    from torchrl_sosf.experiments.config import TrainConfig
    from torchrl_sosf.experiments.loop import run

    torch.set_num_threads(1)
    cfg = OmegaConf.structured(TrainConfig)
    cfg.env.variant = lc.variant
    if name == "half_random":
        cfg.env.random_region, cfg.env.random_prob = "x>0", lc.random_prob
    cfg.seed = lc.seed
    cfg.collector.total_frames = lc.train_frames
    cfg.exploration.annealing_frames = lc.annealing_frames
    cfg.logger.backend = "none"
    cfg.progress = lc.progress
    cfg.output_dir = str(root / name)
    for key, value in lc.overrides.items():
        OmegaConf.update(cfg, key, value, merge=False)
    result = run(OmegaConf.to_object(cfg))
    return {"run": name, "checkpoint": str(result.checkpoint), "score": result.score,
            "eval_score": result.eval_score}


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
    from torchrl_sosf.experiments.config import TrainConfig
    from torchrl_sosf.experiments.loop import load_checkpoint

    state = load_checkpoint(checkpoint)
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), state["config"]))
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
    res["goal_positions"] = env.goal_positions[goal_ids]
    res["gamma"] = cfg.loss.gamma
    res["actions"] = env.ACTIONS
    res["side"] = 2 * grid_cells + 1
    return res


def region_scores(grid) -> dict[str, list[float]]:
    """Per diagonal entry: (mean over x > 0 - mean over x < 0) / std over the grid.

    ``variance``: occupancy variance C_ii of the greedy action (the score);
    ``diag_max``: the plotted diag(Lambda), max over actions.
    """
    from torchrl_sosf.modules import occupancy_covariance, packed_diagonal

    psi, lam, q = grid["psi"], grid["lambda"], grid["action_value"]
    best = q.argmax(-1)  # [G, N]
    _, cov = occupancy_covariance(psi, lam, grid["gamma"])  # [G, N, A, z, z]
    var = cov.diagonal(dim1=-2, dim2=-1)  # [G, N, A, z]
    var_greedy = var.gather(-2, best[..., None, None].expand(*best.shape, 1, var.shape[-1])).squeeze(-2)
    diag_max = packed_diagonal(lam).amax(-2)  # [G, N, z]
    x = grid["position"][..., 0]
    right, left = x > 1e-6, x < -1e-6

    def score(values):  # values [G, N, z]
        spread = values.reshape(-1, values.shape[-1]).std(0).clamp_min(1e-12)
        return ((values[right].mean(0) - values[left].mean(0)) / spread).tolist()

    trace = var_greedy.sum(-1, keepdim=True)
    return {"variance": score(var_greedy), "diag_max": score(diag_max), "trace": score(trace)[0]}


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
    fig, axes = plt.subplots(n_goals, len(panels), figsize=(2.3 * len(panels), 2.2 * n_goals + 0.6),
                             squeeze=False)
    for g in range(n_goals):
        for c, (name, values) in enumerate(panels):
            ax = axes[g, c]
            im = ax.imshow(values[g].reshape(side, side).numpy(), origin="lower", extent=extent,
                           cmap="coolwarm", vmin=vmin, vmax=vmax)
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


def main_impl(lc: LambdaMapConfig) -> Path:
    from torchrl_sosf.experiments.config import ConfigError

    if not 0.0 < lc.random_prob <= 1.0:
        raise ConfigError(f"random_prob must be in (0, 1], got {lc.random_prob!r}")
    if lc.grid_cells < 1:
        raise ConfigError(f"grid_cells must be a positive integer, got {lc.grid_cells!r}")
    start = time.perf_counter()
    out = Path(lc.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    root = Path(lc.runs_dir) / f"{lc.variant}_seed{lc.seed}"
    trained = _pool_map(_train, [(lc, name, root) for name in RUNS], lc.workers)
    scores, rows = {}, []
    for t in trained:
        grid = evaluate_grid(t["checkpoint"], lc.grid_cells)
        z = grid["psi"].shape[-1]
        label = ("half-random (x > 0: p = %g)" % lc.random_prob) if t["run"] == "half_random" else "deterministic"
        for i in range(z):
            plot_entry(grid, i, out / f"lambda_map_{t['run']}_entry{i}.png",
                       f"diag(Lambda)[{i}] on Axes-{lc.variant}, {label}, seed {lc.seed}")
        scores[t["run"]] = s = region_scores(grid)
        for i in range(z):
            rows.append({"run": t["run"], "entry": i, "variance_score": s["variance"][i],
                         "diag_max_score": s["diag_max"][i]})
    wall = time.perf_counter() - start

    with open(out / "lambda_score.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["run", "entry", "variance_score", "diag_max_score"])
        w.writeheader()
        w.writerows(rows)
    hr, det = scores["half_random"], scores["deterministic"]
    best = max(range(len(hr["variance"])), key=lambda i: hr["variance"][i])
    lines = [
        f"# Lambda on half-random Axes-{lc.variant} (Figure 5)",
        "",
        f"`python examples/lambda_map.py {' '.join(sys.argv[1:])}`".replace(" `", "`"),
        "",
        f"Second-Order SF, seed {lc.seed}, {lc.train_frames:,} training frames (epsilon "
        f"1 -> 0.1 over {lc.annealing_frames:,}), on half-random Axes (x > 0: action "
        f"replaced by a random one with p = {lc.random_prob}) and on deterministic Axes.",
        "",
        "| run | score (eps-greedy) | greedy eval |",
        "|---|---:|---:|",
        *[f"| {t['run']} | {t['score']:.3f} | {t['eval_score']:.3f} |" for t in trained],
        "",
        "Stochastic-region score per diagonal entry i: mean over the grid cells with x > 0 "
        "minus mean over x < 0, divided by the standard deviation over all cells "
        f"(grid [-{lc.grid_cells}, {lc.grid_cells}]^2 steps, 4 train goals), of the occupancy "
        "variance C_ii = (1 - gamma) Lambda_ii - (1 - gamma)^2 psi_i^2 of the greedy action "
        "(and, in brackets, of the plotted diag(Lambda), max over actions).",
        "",
        "| entry | half-random | deterministic |",
        "|---:|---:|---:|",
        *[
            f"| {i} | {hr['variance'][i]:+.2f} ({hr['diag_max'][i]:+.2f}) | "
            f"{det['variance'][i]:+.2f} ({det['diag_max'][i]:+.2f}) |"
            for i in range(len(hr["variance"]))
        ],
        f"| trace C | {hr['trace']:+.2f} | {det['trace']:+.2f} |",
        "",
        f"Max over entries of the variance score: half-random {max(hr['variance']):+.2f} "
        f"(entry {best}), deterministic {max(det['variance']):+.2f}. "
        f"Mean over entries: half-random {statistics.fmean(hr['variance']):+.2f}, "
        f"deterministic {statistics.fmean(det['variance']):+.2f}.",
        "",
        f"Wall time: {wall / 60:.1f} min ({lc.workers} worker processes).",
        "",
    ]
    table = out / "lambda_score.md"
    table.write_text("\n".join(lines))
    (out / "lambda_map.json").write_text(json.dumps({
        "config": OmegaConf.to_container(OmegaConf.structured(lc)),
        "runs": trained, "scores": scores, "best_entry": best, "wall_time_s": wall,
    }, indent=2))
    return table


@hydra.main(config_path="configs/lambda_map", config_name="config", version_base="1.3")
def main(cfg) -> None:
    from torchrl_sosf.experiments.config import ConfigError

    try:
        table = main_impl(OmegaConf.to_object(cfg))
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(table.read_text())
    print(f"results written to {table.parent}")


if __name__ == "__main__":
    main()
