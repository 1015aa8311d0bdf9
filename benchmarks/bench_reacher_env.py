"""Throughput of :class:`torchrl_sosf.envs.ReacherEnv` against Metaworld and TorchRL's GymWrapper.

Usage::

    python benchmarks/bench_reacher_env.py               # the table, ~30 s
    python benchmarks/bench_reacher_env.py --steps 5000  # longer timing runs

All in one process, single-threaded torch (``--threads``), the same random sequence of
the 9 discrete actions everywhere (as one-hots for ReacherEnv, as Metaworld's 4-D vectors
otherwise). Rows:

* ``metaworld raw``: ``SawyerReachEnvV3.step(a)`` in a plain Python loop (no resets: its
  ``max_path_length`` is lifted; a Metaworld reset costs ~8 ms, which would slow it down).
* ``GymWrapper(metaworld)``: ``torchrl.envs.GymWrapper`` over that same env, driven by the
  loop a collector runs, ``_, td = env.step_and_maybe_reset(td)`` (no resets either).
* ``ReacherEnv`` rows: the same ``step_and_maybe_reset`` loop, episodes truncated at 150
  steps and auto-reset (resets included in the time). ``batch 8`` counts 8 steps per call.
* ``--learnable``: also ``ReacherEnv`` with the settings of ``env=reacher``
  (``action_repeat=3, observation_norm="centred", observe_mocap=True``); its steps are env
  steps of 3 Metaworld steps each.

Throughput = environment steps / wall time. The machine may be shared: the measurements
are interleaved over ``--repeats`` rounds and the best round of each row is reported.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import torch

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_repeats, add_threads, make_parser  # noqa: E402


def _actions(steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 9, size=steps)


def make_raw_env():
    from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3

    from torchrl_sosf.envs.reacher import GOAL_POSITIONS

    env = SawyerReachEnvV3()
    env._last_rand_vec = np.concatenate([[0.0, 0.95, 0.02], GOAL_POSITIONS[0]])
    env._freeze_rand_vec = True
    env._set_task_called = True
    env.max_path_length = 2**62
    env.reset()
    return env


def bench_raw(env, acts) -> float:
    from torchrl_sosf.envs.reacher import ACTIONS

    vecs = [np.array(v, dtype=np.float32) for _, v in ACTIONS]
    seq = [vecs[a] for a in acts]
    for a in seq[:10]:
        env.step(a)
    t0 = time.perf_counter()
    for a in seq:
        env.step(a)
    return len(seq) / (time.perf_counter() - t0)


def bench_gym_wrapper(env, acts) -> float:
    from torchrl_sosf.envs.reacher import ACTIONS

    vecs = torch.tensor([v for _, v in ACTIONS], dtype=torch.float32)
    seq = vecs[torch.as_tensor(acts)]
    td = env.reset()
    for i in range(10):
        td["action"] = seq[i]
        _, td = env.step_and_maybe_reset(td)
    t0 = time.perf_counter()
    for i in range(len(seq)):
        td["action"] = seq[i]
        _, td = env.step_and_maybe_reset(td)
    return len(seq) / (time.perf_counter() - t0)


def bench_ours(env, acts) -> float:
    n = max(1, env.batch_size.numel())
    calls = max(1, len(acts) // n)
    idx = torch.as_tensor(np.resize(acts, calls * n)).reshape(calls, *env.batch_size)
    seq = torch.nn.functional.one_hot(idx, 9).to(env.action_spec.dtype)
    td = env.reset()
    for i in range(min(10, calls)):
        td["action"] = seq[i]
        _, td = env.step_and_maybe_reset(td)
    t0 = time.perf_counter()
    for i in range(calls):
        td["action"] = seq[i]
        _, td = env.step_and_maybe_reset(td)
    return calls * n / (time.perf_counter() - t0)


def main(argv=None) -> None:
    parser = make_parser(__doc__)
    parser.add_argument("--steps", type=int, default=3000, help="environment steps per measurement")
    add_repeats(parser, 3, "interleaved rounds (best is kept)")
    add_threads(parser, 1)
    parser.add_argument(
        "--full-step", action="store_true", help="also time ReacherEnv(lean_step=False)"
    )
    parser.add_argument(
        "--learnable",
        action="store_true",
        help="also time the env=reacher settings (action_repeat 3, centred, observe_mocap)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    from torchrl.envs import GymWrapper

    from torchrl_sosf.envs.reacher import ReacherEnv

    acts = _actions(args.steps)
    raw = make_raw_env()
    wrapped = GymWrapper(make_raw_env())
    rows = {
        "metaworld raw: SawyerReachEnvV3.step": lambda: bench_raw(raw, acts),
        "GymWrapper(metaworld), step_and_maybe_reset": lambda: bench_gym_wrapper(wrapped, acts),
        "ReacherEnv batch 1 (lean)": (lambda e: lambda: bench_ours(e, acts))(
            ReacherEnv((), seed=0)
        ),
        "ReacherEnv batch 8 (lean)": (lambda e: lambda: bench_ours(e, acts))(
            ReacherEnv((8,), seed=0)
        ),
    }
    if args.full_step:
        rows["ReacherEnv batch 1 (lean_step=False)"] = (lambda e: lambda: bench_ours(e, acts))(
            ReacherEnv((), lean_step=False, seed=0)
        )
    if args.learnable:
        learnable = {"action_repeat": 3, "observation_norm": "centred", "observe_mocap": True}
        for bs in ((), (8,)):
            name = f"ReacherEnv batch {max(1, len(bs) and bs[0])} (lean, env=reacher settings)"
            rows[name] = (lambda e: lambda: bench_ours(e, acts))(
                ReacherEnv(bs, seed=0, **learnable)
            )
    best = {k: 0.0 for k in rows}
    for _ in range(args.repeats):
        for k, f in rows.items():
            best[k] = max(best[k], f())

    raw_sps = best["metaworld raw: SawyerReachEnvV3.step"]
    gym_sps = best["GymWrapper(metaworld), step_and_maybe_reset"]
    print(
        f"steps per measurement: {args.steps}, rounds: {args.repeats}, torch threads: {args.threads}"
    )
    print()
    print("| what | steps/s | us/step | x raw | x GymWrapper |")
    print("|---|---:|---:|---:|---:|")
    for k, sps in best.items():
        print(f"| {k} | {sps:,.0f} | {1e6 / sps:.0f} | {sps / raw_sps:.2f} | {sps / gym_sps:.2f} |")
    ours1, ours8 = best["ReacherEnv batch 1 (lean)"], best["ReacherEnv batch 8 (lean)"]
    print()
    print(
        f"ours/raw: batch 1 {ours1 / raw_sps:.2f}x, batch 8 {ours8 / raw_sps:.2f}x (target >= 0.8x); "
        f"ours/GymWrapper: batch 1 {ours1 / gym_sps:.2f}x, batch 8 {ours8 / gym_sps:.2f}x (target >= 3x)"
    )


if __name__ == "__main__":
    main()
