"""End-to-end Doom training frames/s: ``train_doom.py preset=cpu`` vs the stock DQN control.

Usage::

    python benchmarks/bench_doom_training.py                          # 3 rounds of 12,800 frames
    python benchmarks/bench_doom_training.py --frames 25600 --repeats 5
    python benchmarks/bench_doom_training.py --variants sf dqn sf_linear --override env.door_mode=none

Each round runs, one after the other, as separate processes on the same settings (the
``preset=cpu`` config with ``collector.total_frames=--frames`` and
``collector.init_random_frames=--init-frames``, no evaluation before the last frame, no
checkpoint before the end):

* ``sf``: ``examples/train_doom.py preset=cpu`` (the second-order SF agent, its loss,
  buffer and loop);
* ``sf_linear``: the same with ``model=doom_cpu_linear`` (beta = 0);
* ``sf_subpixel``: the same with ``model.subpixel_decoder=true`` (the decoder's
  transposed convolutions as convolutions + pixel shuffle; equal to float rounding);
* ``dqn``: ``benchmarks/doom_dqn_control.py`` (TorchRL's ``DQNLoss`` on the same env,
  frames, updates per batch, batch size and buffer): the reference.

Both train with the same number of updates per frame (``optim.updates_per_batch`` per
``collector.frames_per_batch``). Reported per variant: frames/s inside the run (frames /
the run's own wall time, which starts after the env and model are built and ends after its
last evaluation) and of the whole process (imports and start-up included), best and
median round, and each SF row's ratio to the DQN control's frames/s of the same round
(median and range over the rounds; the issue's target: >= 0.8x). One torch thread per
process (``OMP_NUM_THREADS=1``), the variants take turns so that other load on the machine
hits them alike; the load average is printed.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import LoadAverage, add_repeats, add_seed, make_parser  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# the SF variants' overrides of preset=cpu; dqn is the control's own script
SF_VARIANTS = {
    "sf": [],
    "sf_linear": ["model=doom_cpu_linear"],
    "sf_subpixel": ["model.subpixel_decoder=true"],
}
VARIANTS = (*SF_VARIANTS, "dqn")
TARGET = 0.8  # the Doom-speed issue: SF frames/s >= 0.8x the DQN control's


def _command(variant: str, overrides: list[str], seed: int, out: Path) -> list[str]:
    if variant == "dqn":
        script = ROOT / "benchmarks" / "doom_dqn_control.py"
        return [sys.executable, str(script), "--seed", str(seed), *overrides]
    script = ROOT / "examples" / "train_doom.py"
    return [
        sys.executable,
        str(script),
        "preset=cpu",
        *SF_VARIANTS[variant],
        f"seed={seed}",
        "progress=false",
        f"output_dir={out}",
        *overrides,
    ]


def _run_wall(variant: str, stdout: str, out: Path) -> tuple[int, float]:
    """``(frames, in-run wall seconds)`` as the run itself reports them."""
    if variant == "dqn":
        line = next(ln for ln in reversed(stdout.splitlines()) if ln.startswith("summary "))
        summary = json.loads(line[len("summary ") :])
        return int(summary["frames"]), float(summary["wall_s"])
    summary = json.loads((out / "summary.json").read_text())
    return int(summary["frames"]), float(summary["wall_time_s"])


def run_once(variant: str, overrides: list[str], seed: int, timeout: float) -> dict:
    """One training run of ``variant`` in a fresh process: its frames/s, in-run and whole."""
    with tempfile.TemporaryDirectory(prefix=f"bench_doom_{variant}_") as tmp:
        out = Path(tmp) / "run"
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
        t0 = time.perf_counter()
        proc = subprocess.run(
            _command(variant, overrides, seed, out),
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
            timeout=timeout,
        )
        whole = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(
                f"{variant} failed (exit {proc.returncode}):\n{proc.stdout[-2000:]}"
                f"\n{proc.stderr[-4000:]}"
            )
        frames, wall = _run_wall(variant, proc.stdout, out)
    return {"frames": frames, "run_fps": frames / wall, "process_fps": frames / whole}


def main(argv=None) -> int:
    p = make_parser(__doc__)
    p.add_argument("--frames", type=int, default=12_800, help="collector.total_frames")
    p.add_argument("--init-frames", type=int, default=1_280, help="collector.init_random_frames")
    p.add_argument("--variants", nargs="+", default=["sf", "dqn"], choices=VARIANTS)
    p.add_argument("--override", nargs="*", default=[], help="extra config overrides, all runs")
    p.add_argument("--timeout", type=float, default=1800, help="seconds per run")
    add_seed(p, 0)
    add_repeats(p, 3, "rounds: every variant runs once per round")
    args = p.parse_args(argv)
    if "dqn" not in args.variants:
        raise SystemExit("--variants must include dqn (the reference of the ratios)")
    overrides = [
        f"collector.total_frames={args.frames}",
        f"collector.init_random_frames={args.init_frames}",
        f"eval.interval_frames={args.frames}",
        f"checkpoint_interval_frames={args.frames}",
        *args.override,
    ]
    load = LoadAverage()
    rows: dict[str, list[dict]] = {v: [] for v in args.variants}
    for r in range(args.repeats):
        for variant in args.variants:
            rows[variant].append(run_once(variant, overrides, args.seed, args.timeout))
            print(
                f"round {r + 1} {variant}: {rows[variant][-1]['run_fps']:.1f} frames/s",
                flush=True,
            )
        load.round()
    load.stop()
    print(
        f"\nDoom training benchmark: preset=cpu, {args.frames:,} frames per run "
        f"({args.init_frames:,} random first), overrides {args.override or 'none'}, "
        f"{args.repeats} rounds, one torch thread per run, {load.header(rounds=True)}\n"
    )
    print(
        "| variant | frames/s in run (median) | best | frames/s whole process (median) "
        "| frames/s / DQN's, same round: median (min-max) |"
    )
    print("|---|---:|---:|---:|---|")
    dqn = [row["run_fps"] for row in rows["dqn"]]
    verdicts = []
    for variant, runs in rows.items():
        fps = [row["run_fps"] for row in runs]
        ratios = [a / b for a, b in zip(fps, dqn)]
        med = statistics.median(ratios)
        print(
            f"| {variant} | {statistics.median(fps):.1f} | {max(fps):.1f} | "
            f"{statistics.median(row['process_fps'] for row in runs):.1f} | "
            f"{med:.2f}x ({min(ratios):.2f}-{max(ratios):.2f}) |"
        )
        if variant != "dqn":
            verdicts.append(
                f"{variant} / dqn: {med:.2f}x (median of the per-round ratios); target >= "
                f"{TARGET}x: {'met' if med >= TARGET else 'NOT met'}"
            )
    print("\n" + "\n".join(verdicts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
