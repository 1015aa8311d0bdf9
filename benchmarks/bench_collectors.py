"""Collection frames/s with 1 and 2 collector processes (TorchRL ``Collector(num_collectors=N)``).

Usage::

    python benchmarks/bench_collectors.py                  # Axes and Doom
    python benchmarks/bench_collectors.py --envs axes --batches 20

For each env the real training policy (the SF model + epsilon-greedy, as built by
``torchrl_sosf.experiments.builders``) collects through:

* ``single``: the in-process ``Collector`` (what ``collector.backend=single`` runs);
* ``multi_sync`` with 1 and 2 worker processes (``collector.backend=multi_sync``), the
  same total number of env copies split over the workers.

Only collection is timed (no learning): ``batches`` batches after ``warmup`` batches, the
variants taking turns for ``repeats`` rounds; the best round is reported. Scaling
efficiency = fps(2 workers) / (2 x fps(1 worker)). Worker processes run one torch
thread each (``OMP_NUM_THREADS=1``).
"""

from __future__ import annotations

import os
import sys
import time

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_repeats, make_parser  # noqa: E402

os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by the worker processes

import torch  # noqa: E402

from torchrl_sosf.experiments import builders  # noqa: E402
from torchrl_sosf.experiments.config import TrainConfig, env_config  # noqa: E402


def _config(env: str, backend: str, workers: int) -> TrainConfig:
    cfg = TrainConfig(env=env_config(env))
    if env == "axes":
        cfg.env.num_envs, cfg.collector.frames_per_batch = 64, 1024
    else:  # Doom: two games in all (one per worker with 2 workers), uint8 pixels
        cfg.env.num_envs, cfg.collector.frames_per_batch = 2, 64
        cfg.env.max_steps = 500
        cfg.model.name, cfg.model.beta, cfg.model.feature_dim = "second_order", 1.0, 8
    cfg.collector.backend, cfg.collector.num_workers = backend, workers
    return cfg


def _measure(env_name: str, backend: str, workers: int, batches: int, warmup: int) -> float:
    cfg = _config(env_name, backend, workers)
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, seed=0)
    model = builders.make_model(cfg, env)
    policy, _ = builders.make_exploration(cfg, model)
    if backend != "single":
        env.close(raise_if_closed=False)
        env = None
    per_batch = cfg.collector.frames_per_batch
    collector = builders.make_collector(
        cfg, env, policy, total_frames=per_batch * (batches + warmup), seed=0
    )
    frames, start = 0, None
    try:
        for i, data in enumerate(collector):
            if i == warmup - 1:
                start = time.perf_counter()
            elif i >= warmup:
                frames += data.numel()
    finally:
        collector.shutdown()
    return frames / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = make_parser(__doc__)
    parser.add_argument("--envs", nargs="+", default=["axes", "doom"], choices=["axes", "doom"])
    parser.add_argument("--batches", type=int, default=None, help="timed batches per round")
    parser.add_argument("--warmup", type=int, default=3)
    add_repeats(parser, 2)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(
        f"{os.cpu_count()} CPUs visible; torch {torch.__version__}; OMP_NUM_THREADS=1 per process"
    )
    for env_name in args.envs:
        batches = args.batches or (30 if env_name == "axes" else 15)
        variants = [("single", 1), ("multi_sync", 1), ("multi_sync", 2)]
        best = {v: 0.0 for v in variants}
        for _ in range(args.repeats):
            for v in variants:
                best[v] = max(best[v], _measure(env_name, *v, batches, args.warmup))
        print(f"\n{env_name}: frames/s (best of {args.repeats} rounds, {batches} batches each)")
        for (backend, workers), fps in best.items():
            print(f"  {backend:<10} workers={workers}: {fps:10.0f}")
        one, two = best[("multi_sync", 1)], best[("multi_sync", 2)]
        print(
            f"  speed-up 2 vs 1 worker: {two / one:.2f}x; scaling efficiency {two / (2 * one):.0%}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
