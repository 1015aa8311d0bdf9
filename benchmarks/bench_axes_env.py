"""Throughput (and calibration) of :class:`torchrl_sosf.envs.AxesEnv`.

Usage::

    python benchmarks/bench_axes_env.py                 # steps/s table
    python benchmarks/bench_axes_env.py --steps 500     # longer timing runs
    python benchmarks/bench_axes_env.py --calibrate     # random / eps-greedy / optimal
    python benchmarks/bench_axes_env.py --calibrate --goal-radius 3 --step-size 0.5

Throughput = batch_size x steps / wall time, single-threaded torch
(``--threads`` to change), random one-hot actions drawn up front. Columns:

* ``step_and_maybe_reset``: the public TorchRL loop a collector runs,
  ``td, td_ = env.step_and_maybe_reset(td_)`` (step, ``step_mdp``, partial reset
  of the done sub-envs).
* ``rollout``: ``env.rollout(steps, policy, break_when_any_done=False)``
  (same loop plus the stacking of the trajectory).
* ``_step``: the raw transition ``env._step(td)`` on a fixed input tensordict,
  no TorchRL bookkeeping and no resets.

``--calibrate`` measures the mean reward per step (total reward / total steps
over complete episodes) of three policies on train and test goals: uniform
random, epsilon-greedy (``env.optimal_action`` with each action replaced, with
probability ``--epsilon`` = 0.1, by a uniform random one: how trained agents are
measured) and optimal (greedy shortest-path). Each is measured by Monte-Carlo
through the env and exactly, by :func:`torchrl_sosf.envs.axes.exact_score`
(probability mass propagated over the lattice, with the arena's walls; the random
row is independent of the env's stepping code, the epsilon-greedy and optimal rows
read the greedy action of every lattice cell from ``env.optimal_action``).
``--arena-scale`` (default: the env's, 2) calibrates another box, ``--arena-scale none``
the open lattice.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch
from tensordict.nn import TensorDictModule

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.envs.axes import CALIBRATION_POLICIES, exact_score

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, add_threads, make_parser  # noqa: E402


def _random_actions(env: AxesEnv, steps: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, 4, (steps, *env.batch_size), generator=g)
    return torch.nn.functional.one_hot(idx, 4).to(env.action_spec.dtype)


def bench_step_and_maybe_reset(env: AxesEnv, steps: int) -> float:
    actions = _random_actions(env, steps)
    td_ = env.reset()
    for i in range(min(5, steps)):  # warm-up
        td_.set("action", actions[i])
        _, td_ = env.step_and_maybe_reset(td_)
    t0 = time.perf_counter()
    for i in range(steps):
        td_.set("action", actions[i])
        _, td_ = env.step_and_maybe_reset(td_)
    return time.perf_counter() - t0


class _ReplayPolicy(torch.nn.Module):
    def __init__(self, actions: torch.Tensor) -> None:
        super().__init__()
        self.actions = actions
        self.i = 0

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.actions[self.i % self.actions.shape[0]]
        self.i += 1
        return a


def bench_rollout(env: AxesEnv, steps: int) -> float:
    policy = TensorDictModule(
        _ReplayPolicy(_random_actions(env, steps)), in_keys=["observation"], out_keys=["action"]
    )
    env.rollout(min(5, steps), policy, break_when_any_done=False)  # warm-up
    t0 = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return time.perf_counter() - t0


def bench_raw_step(env: AxesEnv, steps: int) -> float:
    td = env.reset()
    td.set("action", _random_actions(env, 1)[0])
    for _ in range(min(5, steps)):
        env._step(td)
    t0 = time.perf_counter()
    for _ in range(steps):
        env._step(td)
    return time.perf_counter() - t0


# ----------------------------------------------------------------- calibration
POLICIES = CALIBRATION_POLICIES  # ("random", "eps-greedy", "optimal")


def _policy_label(policy: str, epsilon: float) -> str:
    return f"eps{epsilon:g}-greedy" if policy == "eps-greedy" else policy


def measure_score(env: AxesEnv, policy: str, steps: int, epsilon: float = 0.1) -> tuple[float, int]:
    """Mean reward per step over the episodes that *start* at the first reset.

    ``policy`` is ``"random"`` (``env.rand_action``), ``"optimal"``
    (``env.optimal_action``) or ``"eps-greedy"``: ``env.optimal_action``, each
    action replaced with probability ``epsilon`` by one drawn uniformly from the 4
    (so it differs from the greedy one with probability ``3/4 * epsilon``); the
    random draws come from torch's global generator, like ``rand_action``.

    Only the first episode of every sub-env is counted, so each is complete when
    ``steps >= env.max_steps``. Returns ``(total_reward / total_steps, episodes)``.
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    td = env.reset()
    total_r = torch.zeros(env.batch_size)
    total_n = torch.zeros(env.batch_size)
    alive = torch.ones(env.batch_size, dtype=torch.bool)
    for _ in range(steps):
        if policy == "random":
            td = env.rand_action(td)
        elif policy == "optimal":
            td.set("action", env.optimal_action(td))
        else:
            greedy = env.optimal_action(td)
            explore = torch.rand(env.batch_size) < epsilon
            rand_idx = torch.randint(0, 4, env.batch_size)
            rand = torch.nn.functional.one_hot(rand_idx, 4).to(greedy.dtype)
            td.set("action", torch.where(explore.unsqueeze(-1), rand, greedy))
        td, td_ = env.step_and_maybe_reset(td)
        r = td["next", "reward"].squeeze(-1)
        total_r += torch.where(alive, r, 0.0)
        total_n += alive.float()
        alive &= ~td["next", "done"].squeeze(-1)
        td = td_
    assert not alive.any(), "some episodes did not finish"
    return (total_r.sum() / total_n.sum()).item(), int(alive.numel())


def calibrate(args: argparse.Namespace) -> None:
    geometry = {}
    if args.goal_radius is not None:
        geometry["goal_radius"] = args.goal_radius
    if args.step_size is not None:
        geometry["step_size"] = args.step_size
    if args.test_goal_coord is not None:
        geometry["test_goal_coord"] = args.test_goal_coord
    if args.arena_scale is not None:
        geometry["arena_scale"] = None if args.arena_scale == "none" else float(args.arena_scale)
    ref = AxesEnv(**geometry)
    print(
        f"goal_radius={ref.goal_radius:g} step_size={ref.step_size:g} "
        f"test_goal_coord={ref.test_goal_coord:g} max_steps={ref.max_steps} "
        f"arena_scale={ref.arena_scale} epsilon={args.epsilon:g}"
    )
    print(
        f"{'policy':<14} {'goals':<6} {'variant':<7} {'episodes':>9} "
        f"{'monte-carlo':>12} {'exact':>9}"
    )
    for policy in POLICIES:
        for goals in ("train", "test"):
            for variant in ("easy", "hard"):
                env = AxesEnv(args.calib_batch, variant, goals, seed=args.seed, **geometry)
                torch.manual_seed(args.seed)  # random actions come from the global RNG
                score, n = measure_score(env, policy, env.max_steps, args.epsilon)
                ids = (env.train_goal_ids if goals == "train" else env.test_goal_ids).tolist()
                # the goals are equally likely: the mean of the per-goal exact scores
                exact = sum(exact_score(env, policy, i, epsilon=args.epsilon) for i in ids)
                exact /= len(ids)
                label = _policy_label(policy, args.epsilon)
                print(f"{label:<14} {goals:<6} {variant:<7} {n:>9} {score:>12.4f} {exact:>9.4f}")


def main() -> None:
    parser = make_parser(__doc__)
    parser.add_argument("--steps", type=int, default=200, help="timed steps per measurement")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--variant", default="easy", choices=AxesEnv.VARIANTS)
    add_threads(parser, 1)
    parser.add_argument("--calibrate", action="store_true", help="print calibration table")
    parser.add_argument("--calib-batch", type=int, default=65536)
    add_seed(parser, 0)
    parser.add_argument(
        "--goal-radius", type=float, default=None, help="calibrate another geometry"
    )
    parser.add_argument("--step-size", type=float, default=None)
    parser.add_argument("--test-goal-coord", type=float, default=None)
    parser.add_argument(
        "--arena-scale", default=None, help="the arena box (a number >= 1, or 'none': no walls)"
    )
    parser.add_argument(
        "--epsilon",
        type=float,
        default=0.1,
        help="exploration rate of the eps-greedy calibration row",
    )
    args = parser.parse_args()
    if args.steps < 1:
        parser.error("--steps must be >= 1")
    if not 0.0 <= args.epsilon <= 1.0:
        parser.error("--epsilon must be in [0, 1]")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    if args.calibrate:
        calibrate(args)
        return

    print(f"AxesEnv(variant={args.variant!r}), {args.steps} steps, torch threads={args.threads}")
    header = f"{'batch':>6} {'step_and_maybe_reset':>22} {'rollout':>14} {'_step (raw)':>14}"
    print(header)
    print("-" * len(header))
    for bs in args.batch_sizes:
        env = AxesEnv(bs, args.variant, seed=args.seed)
        rates = []
        for fn in (bench_step_and_maybe_reset, bench_rollout, bench_raw_step):
            wall = fn(env, args.steps)
            rates.append(bs * args.steps / wall)
        print(f"{bs:>6} " + " ".join(f"{r:>{w},.0f}" for r, w in zip(rates, (22, 14, 14))))
    print("(env steps/s = batch x steps / wall time)")


if __name__ == "__main__":
    main()
