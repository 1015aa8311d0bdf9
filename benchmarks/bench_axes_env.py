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
through the env and exactly (probability mass propagated over the lattice; the
random and optimal rows are independent of the env code, the epsilon-greedy row
reads the greedy action of every lattice cell from ``env.optimal_action``).
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_sosf.envs import AxesEnv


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
POLICIES = ("random", "eps-greedy", "optimal")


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


def _lattice(env: AxesEnv, goal_id: int):
    s = env.step_size
    goal = [round(v / s) for v in env.goal_positions[goal_id].tolist()]
    w = env.max_steps + 2 + max(abs(goal[0]), abs(goal[1]))
    xs = torch.arange(-w, w + 1, dtype=torch.float64)
    gx, gy = goal
    dist = s * torch.sqrt((xs[:, None] - gx) ** 2 + (xs[None, :] - gy) ** 2)
    p = torch.zeros(2 * w + 1, 2 * w + 1, dtype=torch.float64)
    p[w - 1 : w + 2, w - 1 : w + 2] = 1.0 / 9.0
    return w, gx, gy, dist, p


def exact_random_score(env: AxesEnv, goal_id: int) -> float:
    """Exact mean reward per step of the uniform random policy for one goal.

    Propagates the probability mass of the not-yet-terminated walker over the
    lattice (start uniform on the 3x3 block), for ``env.max_steps`` steps.
    """
    w, gx, gy, dist, p = _lattice(env, goal_id)
    total_r, total_n = 0.0, 0.0
    for _ in range(env.max_steps):
        total_n += p.sum().item()
        q = torch.zeros_like(p)
        q[1:, :] += p[:-1, :] / 4
        q[:-1, :] += p[1:, :] / 4
        q[:, 1:] += p[:, :-1] / 4
        q[:, :-1] += p[:, 1:] / 4
        total_r -= (q * dist).sum().item()
        q[w + gx, w + gy] = 0.0  # terminated
        p = q
    return total_r / total_n


def exact_epsilon_greedy_score(env: AxesEnv, goal_id: int, epsilon: float) -> float:
    """Exact mean reward per step of the epsilon-greedy policy for one goal.

    The policy of :func:`measure_score`: ``env.optimal_action`` (evaluated once on
    every lattice cell, so ties break exactly as in the env), replaced with
    probability ``epsilon`` by a uniform random action. The probability mass of
    the not-yet-terminated walker is propagated as in :func:`exact_random_score`
    (``epsilon=1`` gives the random policy, ``epsilon=0`` the optimal one).
    """
    w, gx, gy, dist, p = _lattice(env, goal_id)
    n = 2 * w + 1
    cells = torch.stack(
        torch.meshgrid(torch.arange(-w, w + 1), torch.arange(-w, w + 1), indexing="ij"), -1
    )
    # the same float32 positions the env produces: cells * step_size
    position = cells.to(torch.float32).mul_(env.step_size)
    goal_ids = torch.full((n, n), goal_id, dtype=torch.int64)
    state = TensorDict(position=position, goal_id=goal_ids, batch_size=(n, n))
    greedy = env.optimal_action(state).to(torch.float64)
    pi = (1.0 - epsilon) * greedy + epsilon / 4  # [n, n, 4], order up, down, left, right
    total_r, total_n = 0.0, 0.0
    for _ in range(env.max_steps):
        total_n += p.sum().item()
        m = p.unsqueeze(-1) * pi
        q = torch.zeros_like(p)
        q[:, 1:] += m[:, :-1, 0]  # up: y + 1
        q[:, :-1] += m[:, 1:, 1]  # down: y - 1
        q[:-1, :] += m[1:, :, 2]  # left: x - 1
        q[1:, :] += m[:-1, :, 3]  # right: x + 1
        total_r -= (q * dist).sum().item()
        q[w + gx, w + gy] = 0.0  # terminated
        p = q
    return total_r / total_n


def exact_optimal_score(env: AxesEnv, goal_id: int) -> float:
    """Mean reward per step of the greedy policy from each of the 9 start cells."""
    positions = (
        torch.tensor([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=torch.float32)
        * env.step_size
    )
    goal_ids = torch.full((9,), goal_id)
    disp = env.action_displacements
    goal_xy = env.goal_positions[goal_ids]
    total_r = torch.zeros(9, dtype=torch.float64)
    total_n = torch.zeros(9)
    alive = torch.ones(9, dtype=torch.bool)
    for _ in range(env.max_steps):
        nxt = positions.unsqueeze(-2) + disp
        d = torch.linalg.vector_norm(nxt - goal_xy.unsqueeze(-2), dim=-1)
        best, idx = d.min(-1)
        positions = torch.where(alive[:, None], nxt[torch.arange(9), idx], positions)
        total_r -= torch.where(alive, best, 0.0).double()
        total_n += alive.float()
        alive &= best >= env.step_size / 2
    return (total_r.sum() / total_n.sum()).item()


def exact_score(env: AxesEnv, goal_id: int, policy: str, epsilon: float = 0.1) -> float:
    if policy == "random":
        return exact_random_score(env, goal_id)
    if policy == "optimal":
        return exact_optimal_score(env, goal_id)
    return exact_epsilon_greedy_score(env, goal_id, epsilon)


def calibrate(args: argparse.Namespace) -> None:
    geometry = {}
    if args.goal_radius is not None:
        geometry["goal_radius"] = args.goal_radius
    if args.step_size is not None:
        geometry["step_size"] = args.step_size
    if args.test_goal_coord is not None:
        geometry["test_goal_coord"] = args.test_goal_coord
    ref = AxesEnv(**geometry)
    print(
        f"goal_radius={ref.goal_radius:g} step_size={ref.step_size:g} "
        f"test_goal_coord={ref.test_goal_coord:g} max_steps={ref.max_steps} "
        f"epsilon={args.epsilon:g}"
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
                # goals are symmetric, and equally likely: average of the per-goal scores
                exact = sum(exact_score(env, i, policy, args.epsilon) for i in ids) / len(ids)
                label = _policy_label(policy, args.epsilon)
                print(f"{label:<14} {goals:<6} {variant:<7} {n:>9} {score:>12.4f} {exact:>9.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed steps per measurement")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--variant", default="easy", choices=AxesEnv.VARIANTS)
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--calibrate", action="store_true", help="print calibration table")
    parser.add_argument("--calib-batch", type=int, default=65536)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--goal-radius", type=float, default=None, help="calibrate another geometry"
    )
    parser.add_argument("--step-size", type=float, default=None)
    parser.add_argument("--test-goal-coord", type=float, default=None)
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
