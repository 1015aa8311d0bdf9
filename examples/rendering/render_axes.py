"""Draws the Axes task: the lattice, the 4 train and 4 test goals, the start cells and
optimal trajectories from the environment itself (``AxesEnv.optimal_action``).

    python examples/rendering/render_axes.py --out docs/images/axes.png
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

from torchrl_sosf.envs import AxesEnv


def _optimal_policy(env: AxesEnv):
    """The shortest-path policy of ``env`` as a TorchRL policy callable."""
    return lambda td: td.set("action", env.optimal_action(td))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/images/axes.png")
    args = parser.parse_args(argv)

    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    for goals, colour in (("train", "tab:green"), ("test", "tab:red")):
        env = AxesEnv(batch_size=64, variant="hard", goals=goals, seed=1)
        ids = env.train_goal_ids if goals == "train" else env.test_goal_ids
        pos = env.goal_positions[ids]
        ax.scatter(
            pos[:, 0], pos[:, 1], s=160, c=colour, marker="*", label=f"{goals} goals", zorder=3
        )
        # one optimal trajectory per goal: roll out the greedy shortest-path policy
        td = env.reset()
        traj = env.rollout(
            25,
            _optimal_policy(env),
            tensordict=td,
            auto_reset=False,
            break_when_any_done=False,
        )
        for gid in ids.tolist():
            (idx,) = (td["goal_id"] == gid).nonzero(as_tuple=True)
            if len(idx) == 0:
                continue
            i = idx[0].item()
            path = torch.cat([td["position"][i : i + 1], traj["next", "position"][i]])
            done = traj["next", "terminated"][i].squeeze(-1).nonzero()
            end = done[0].item() + 2 if len(done) else len(path)
            ax.plot(path[:end, 0], path[:end, 1], c=colour, alpha=0.6, lw=1.5)
    s = env.step_size
    starts = torch.tensor([(x * s, y * s) for x in (-1, 0, 1) for y in (-1, 0, 1)])
    ax.scatter(starts[:, 0], starts[:, 1], s=25, c="k", label="start cells", zorder=3)
    lim = env.goal_radius + 2 * s
    ticks = torch.arange(-round(lim / s), round(lim / s) + 1) * s
    ax.set_xticks(ticks, minor=True)
    ax.set_yticks(ticks, minor=True)
    ax.grid(which="minor", alpha=0.25)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_title(
        f"Axes: step {s}, train goals at R = {env.goal_radius:.2f}, test at (±{env.test_goal_coord:.2f}, ±{env.test_goal_coord:.2f})",
        fontsize=8,
    )
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
