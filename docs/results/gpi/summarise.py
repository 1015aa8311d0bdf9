"""Collects the summary.json files of run_gpi.sh into results.md / runs.csv (mean +- std over seeds).

python docs/results/gpi/summarise.py RUNS_DIR docs/results/gpi
"""

import csv
import json
import statistics
import sys
from pathlib import Path

runs, out = Path(sys.argv[1]), Path(sys.argv[2])
MODES = [
    ("gpistop", "multi-task, terminal=stop, GPI"),
    ("nogpistop", "multi-task, terminal=stop, no GPI (test goal 4+k: policy k)"),
    ("gpi", "multi-task, terminal=absorbing, GPI"),
    ("nogpi", "multi-task, terminal=absorbing, no GPI"),
    ("single", "single policy (today's transfer)"),
]
ROWS = [(m, mode, label) for m in ("second_order", "linear") for mode, label in MODES]
KINDS = [
    ("multistop", "multi-task, terminal=stop"),
    ("multi", "multi-task, terminal=absorbing"),
    ("single", "single policy"),
]
FIELDS = [
    ("eval_reward_per_step", "greedy reward/step"),
    ("eval_goal_reached", "greedy goal reached"),
    ("score_reward_per_step_last_window", "train-window reward/step"),
    ("goal_reached_last_window", "train-window goal reached"),
]
records = []
for seed_dir in sorted(runs.glob("seed*")):
    for model, mode, _ in ROWS:
        f = seed_dir / f"transfer_{model}_{mode}" / "summary.json"
        if f.is_file():
            s = json.loads(f.read_text())
            records.append(
                {"seed": s["seed"], "model": model, "mode": mode, **{k: s[k] for k, _ in FIELDS}}
            )
    for model in ("second_order", "linear"):
        for kind, _ in KINDS:
            f = seed_dir / f"train_{model}_{kind}" / "summary.json"
            if f.is_file():
                s = json.loads(f.read_text())
                records.append(
                    {
                        "seed": s["seed"],
                        "model": model,
                        "mode": f"train_{kind}",
                        **{k: s[k] for k, _ in FIELDS},
                    }
                )
with open(out / "runs.csv", "w", newline="") as fh:
    w = csv.DictWriter(fh, ["seed", "model", "mode", *[k for k, _ in FIELDS]])
    w.writeheader()
    w.writerows(records)


def cell(model, mode, key):
    vals = [r[key] for r in records if r["model"] == model and r["mode"] == mode]
    vals = [v for v in vals if v == v]
    if not vals:
        return "n/a"
    sd = f" +- {statistics.stdev(vals):.2f}" if len(vals) > 1 else ""
    return f"{statistics.mean(vals):.2f}{sd}"


seeds = sorted({r["seed"] for r in records})
lines = [
    f"Seeds: {seeds} (mean +- std where more than one).",
    "",
    "Transfer to the 4 test goals of Axes-hard:",
    "",
    "| Model | Policy | " + " | ".join(n for _, n in FIELDS) + " |",
    "|---|---|" + "---|" * len(FIELDS),
]
for model, mode, label in ROWS:
    lines.append(
        f"| {model} | {label} | " + " | ".join(cell(model, mode, k) for k, _ in FIELDS) + " |"
    )
lines += [
    "",
    "Training runs (train goals; multi-task: each goal's own policy):",
    "",
    "| Model | Kind | " + " | ".join(n for _, n in FIELDS) + " |",
    "|---|---|" + "---|" * len(FIELDS),
]
for model in ("second_order", "linear"):
    for kind, label in KINDS:
        lines.append(
            f"| {model} | {label} | "
            + " | ".join(cell(model, f"train_{kind}", k) for k, _ in FIELDS)
            + " |"
        )
(out / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
