"""Collects the summary.json files of gpi_run.sh into table.md / runs.csv / goal_reached.png.

python benchmarks/gpi_summarise.py RUNS_DIR docs/results/gpi

Mean +- std over the seeds that ran (the number of seeds is given per row).
"""

import csv
import json
import statistics
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

runs, out = Path(sys.argv[1]), Path(sys.argv[2])
MODES = [
    ("gpistop", "multi-task, stop, gamma 0.99, GPI"),
    ("nogpistop", "multi-task, stop, gamma 0.99, no GPI"),
    ("gpiabs", "multi-task, absorbing, gamma 0.5, GPI"),
    ("nogpiabs", "multi-task, absorbing, gamma 0.5, no GPI"),
    ("gpi", "multi-task, absorbing, gamma 0.99, GPI"),
    ("nogpi", "multi-task, absorbing, gamma 0.99, no GPI"),
    ("single", "single policy, gamma 0.99 (today's transfer)"),
    ("singleshort", "single policy, gamma 0.5 (today's transfer)"),
]
MODELS = ("second_order", "linear")
KINDS = [
    ("multistop", "multi-task, stop, gamma 0.99"),
    ("multiabs", "multi-task, absorbing, gamma 0.5"),
    ("multi", "multi-task, absorbing, gamma 0.99"),
    ("single", "single policy, gamma 0.99"),
    ("singleshort", "single policy, gamma 0.5"),
]
FIELDS = [
    ("eval_reward_per_step", "greedy reward/step"),
    ("eval_goal_reached", "greedy goal reached"),
    ("eval_episode_return", "greedy return/episode"),
    ("score_reward_per_step_last_window", "train-window reward/step"),
    ("goal_reached_last_window", "train-window goal reached"),
    ("episode_return_last_window", "train-window return/episode"),
]
records = []
for seed_dir in sorted(runs.glob("seed*")):
    for model in MODELS:
        names = [(f"transfer_{model}_{m}", m) for m, _ in MODES]
        names += [(f"train_{model}_{k}", f"train_{k}") for k, _ in KINDS]
        for name, mode in names:
            f = seed_dir / name / "summary.json"
            if f.is_file():
                s = json.loads(f.read_text())
                row = {"seed": s["seed"], "model": model, "mode": mode}
                records.append(row | {k: s[k] for k, _ in FIELDS})
with open(out / "runs.csv", "w", newline="") as fh:
    w = csv.DictWriter(fh, ["seed", "model", "mode", *[k for k, _ in FIELDS]])
    w.writeheader()
    w.writerows(records)


def values(model, mode, key):
    vals = [r[key] for r in records if r["model"] == model and r["mode"] == mode]
    return [v for v in vals if v == v]  # nan: no episode ended in the window


def cell(model, mode, key):
    vals = values(model, mode, key)
    if not vals:
        return "n/a"
    sd = f" +- {statistics.stdev(vals):.2f}" if len(vals) > 1 else ""
    return f"{statistics.mean(vals):.2f}{sd}"


def seeds(model, mode):
    return len([r for r in records if r["model"] == model and r["mode"] == mode])


header = "| Model | Policy | seeds | " + " | ".join(n for _, n in FIELDS) + " |"
rule = "|---|---|---|" + "---|" * len(FIELDS)
lines = ["Transfer to the 4 test goals of Axes-hard (bounded arena):", "", header, rule]
for model in MODELS:
    for mode, label in MODES:
        if seeds(model, mode):
            cells = " | ".join(cell(model, mode, k) for k, _ in FIELDS)
            lines.append(f"| {model} | {label} | {seeds(model, mode)} | {cells} |")
lines += ["", "Training runs (train goals; multi-task: each goal's own policy):", "", header, rule]
for model in MODELS:
    for kind, label in KINDS:
        mode = f"train_{kind}"
        if seeds(model, mode):
            cells = " | ".join(cell(model, mode, k) for k, _ in FIELDS)
            lines.append(f"| {model} | {label} | {seeds(model, mode)} | {cells} |")
(out / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))

# the figure: greedy goal-reached rate and return per episode on the test goals, per seed
shown = [(m, label) for m, label in MODES if any(seeds(model, m) for model in MODELS)]
fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
for ax, key, title in (
    (axes[0], "eval_goal_reached", "greedy goal reached (test goals)"),
    (axes[1], "eval_episode_return", "greedy return per episode (test goals)"),
):
    for i, model in enumerate(MODELS):
        for j, (mode, _) in enumerate(shown):
            vals = values(model, mode, key)
            if not vals:
                continue
            x = j + (i - 0.5) * 0.38
            ax.bar(x, statistics.mean(vals), width=0.36, color=f"C{i}", alpha=0.6)
            ax.plot([x] * len(vals), vals, "k.", ms=5)
    ax.set_xticks(range(len(shown)))
    ax.set_xticklabels(
        [label.replace(", ", "\n").replace(" (", "\n(") for _, label in shown], fontsize=7
    )
    ax.set_title(title)
axes[0].set_ylim(0, 1.05)
axes[0].legend(
    [plt.Rectangle((0, 0), 1, 1, color=f"C{i}", alpha=0.6) for i in range(2)],
    MODELS,
    loc="upper left",
    fontsize=8,
)
fig.suptitle("GPI transfer on Axes-hard (bars: mean over seeds, dots: seeds)")
fig.tight_layout()
fig.savefig(out / "goal_reached.png", dpi=110)
