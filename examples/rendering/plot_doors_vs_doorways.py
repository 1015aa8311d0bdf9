"""doors_vs_doorways.png: goal-reached rates of the DQN control and the SF agent on the
paper's doors against open doorways. Reads the DQN logs and the SF runs'
metrics.csv under docs/results/doom/ and writes docs/results/doom/open_doorways/doors_vs_doorways.png.

    python examples/rendering/plot_doors_vs_doorways.py
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results" / "doom"
Curve = tuple[list[int], list[float], list[float]]  # frames, greedy, training rates


def dqn_log(path: Path) -> Curve:
    """The ``frames ... greedy_reached G ... train_reached T`` lines of doom_dqn_control."""
    xs, greedy, train = [], [], []
    pattern = r"frames (\d+) .* greedy_reached ([\d.]+) .* train_reached ([\d.]+)"
    for line in path.read_text().splitlines():
        if m := re.match(pattern, line):
            xs.append(int(m[1]))
            greedy.append(float(m[2]))
            train.append(float(m[3]))
    return xs, greedy, train


def sf_metrics(path: Path) -> Curve:
    """The evaluation rows of a train_doom run's metrics.csv (eval columns repeat per row)."""
    xs, greedy, train, seen = [], [], [], set()
    with path.open() as f:
        for row in csv.DictReader(f):
            frames = row.get("eval/frames", "")
            if frames in ("", "nan") or frames in seen:
                continue
            seen.add(frames)
            xs.append(int(float(frames)))
            greedy.append(float(row["eval/goal_reached"]))
            train.append(float(row["train/goal_reached"]))
    return xs, greedy, train


def main() -> None:
    runs = [
        ("DQN, doors (40k buffer)", dqn_log(RESULTS / "exploration_replay/dqn_n8_gamma099_buf40k.log"), "C0", "--"),
        ("DQN, doorways (40k buffer)", dqn_log(RESULTS / "open_doorways/dqn_n8_gamma099_buf40k_doorways.log"), "C0", "-"),
        ("DQN, doorways (15k buffer)", dqn_log(RESULTS / "open_doorways/dqn_n8_gamma099_buf15k_doorways.log"), "C2", "-"),
        ("SF second-order, doors (15k buffer)", sf_metrics(RESULTS / "n_step_loss_q/so_n8_gamma099_seed0/metrics.csv"), "C1", "--"),
        ("SF second-order, doorways (15k buffer)", sf_metrics(RESULTS / "open_doorways/so_n8_gamma099_doorways_seed0/metrics.csv"), "C1", "-"),
    ]  # fmt: skip
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for name, (xs, greedy, train), color, style in runs:
        axes[0].plot(xs, greedy, style, color=color, marker="o", ms=3, label=name)
        axes[1].plot(xs, train, style, color=color, marker="o", ms=3, label=name)
    axes[0].set_title("greedy evaluation, full task")
    axes[1].set_title("training (epsilon-greedy, curriculum until 120k)")
    for ax in axes:
        ax.set_xlabel("frames")
        ax.set_ylabel("goal reached (share of episodes)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.8, color="grey", lw=0.8, ls=":")  # the target
    axes[1].legend(fontsize=8, loc="upper left")
    fig.suptitle(
        "Doom four rooms, seed 0, loss.n_steps=8, gamma 0.99: the paper's doors against open doorways"
    )
    fig.tight_layout()
    fig.savefig(RESULTS / "open_doorways/doors_vs_doorways.png", dpi=100)


if __name__ == "__main__":
    main()
