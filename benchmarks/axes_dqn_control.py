"""Independent control for Axes transfer: a stock TorchRL DQN trained from scratch.

The from-scratch baseline of the transfer benchmark: how many frames a plain DQN needs to
reach the Axes goals (by default the *test* goals, the diagonal ones a transfer run
re-targets). Nothing of this project's learning code is used: TorchRL's ``DQNLoss``
(one-step TD(0), no n-step returns), a ``QValueActor`` over an ``MLP`` (2 hidden layers
of 64 ReLU units: 4,740 parameters on the hard R^4 observation, against ~2,100 of the
paper's Axes SF model), ``EGreedyModule``, a stock ``Collector``, a
``TensorDictReplayBuffer`` and ``SoftUpdate`` / ``HardUpdate``. Only the env is the
project's, built by ``torchrl_sosf.experiments.builders.make_env`` from an ``AxesEnvConfig``, so
the observation is the one the SF runs see (``env.observation=paper``, as
``examples/paper_configs/reproduce/preset/full.yaml``):

* ``--variant hard``: R^4, the agent's and the goal's ``(x, y)``: the goal is observed.
* ``--variant easy``: the paper's R^8 (the 8 goal distances) does not say which goal is
  active, so the MLP reads it concatenated with a one-hot of ``task_id`` (= ``goal_id``,
  8 entries): the task id the multi-task SF models (``model.num_policies=4``) read too.
  With ``--observation contextual`` (R^13, the active goal already in it) no one-hot is
  added.

The hyper-parameters are the SF runs' defaults (``torchrl_sosf/experiments/config.py``):
64 envs, 1,024 frames per batch, 32 updates of 256 transitions per batch once 5,000
frames are in, Adam lr 1e-3, gradient norm clipped at 10, gamma 0.99, a 100k buffer,
epsilon 1 -> 0.1 annealed over ``--anneal-frames`` (200k: the transfer runs'), a soft
target with tau 0.01 per update.

Every ``--eval-every`` frames the GREEDY policy (the actor without its ``EGreedyModule``,
``ExplorationType.DETERMINISTIC``) is evaluated on a separate env (seed + 10,000) as the
SF runs evaluate (``torchrl_sosf/experiments/loop.py``, ``eval.num_envs=64``,
``eval.steps=100``): a 100-step rollout of 64 envs (each goal of the set drawn ~16 times per
round of episodes, every env runs >= 4 episodes); over the episodes that end in it, the
goal-reached rate (an episode reaches its goal when it ends by ``terminated``) and the
mean return. That rate counts finished episodes, so a goal reached in few steps weighs
more than one never reached; the line also prints ``balanced``, the rate over exactly one
episode per env with the goals assigned round-robin (16 per goal), and the final summary
gives it per goal.

    OMP_NUM_THREADS=1 python benchmarks/axes_dqn_control.py --variant hard --goals test \\
        --frames 150000 --seed 0

The last line is ``SUMMARY {json}`` (:func:`train_dqn`'s dict).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from torchrl_sosf._validation import is_int
from torchrl_sosf.envs.axes import GOAL_SETS, OBSERVATIONS, VARIANTS
from torchrl_sosf.experiments.builders import make_env
from torchrl_sosf.experiments.config import AxesEnvConfig

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, add_threads, make_parser  # noqa: E402

NUM_GOALS = 8  # AxesEnv's goal table: train 0-3, test 4-7
GOAL_IDS = {"train": (0, 1, 2, 3), "test": (4, 5, 6, 7)}
EVAL_SEED_OFFSET = 10_000  # as loop.py's eval env


def make_axes_env(
    variant: str, goals: str, observation: str, num_envs: int, seed: int, max_steps: int = 25
) -> EnvBase:
    """The Axes env of an SF run with these settings (``builders.make_env``)."""
    cfg = AxesEnvConfig(variant=variant, goals=goals, observation=observation, max_steps=max_steps)
    return make_env(cfg, num_envs=num_envs, seed=seed)


class TaskOneHotMLP(nn.Module):
    """Q-values from ``cat(observation, one_hot(task_id))``: easy Axes in the paper's R^8,
    whose observation does not say which goal is active."""

    def __init__(self, obs_dim: int, num_actions: int, hidden: int, num_tasks: int = NUM_GOALS):
        super().__init__()
        self.num_tasks = num_tasks
        self.mlp = MLP(obs_dim + num_tasks, num_actions, num_cells=[hidden, hidden])

    def forward(self, observation: torch.Tensor, task_id: torch.Tensor) -> torch.Tensor:
        task = nn.functional.one_hot(task_id, self.num_tasks).to(observation.dtype)
        return self.mlp(torch.cat([observation, task], dim=-1))


def make_q_actor(env: EnvBase, variant: str, observation: str, hidden: int) -> QValueActor:
    """A ``QValueActor`` over a 2-hidden-layer MLP; easy + paper: it also reads ``task_id``."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    num_actions = env.action_spec.shape[-1]
    if variant == "easy" and observation == "paper":
        net = TaskOneHotMLP(obs_dim, num_actions, hidden)
        return QValueActor(net, in_keys=["observation", "task_id"], spec=env.action_spec)
    net = MLP(obs_dim, num_actions, num_cells=[hidden, hidden])
    return QValueActor(net, in_keys=["observation"], spec=env.action_spec)


@torch.no_grad()
def greedy_eval(actor: QValueActor, env: EnvBase, steps: int) -> tuple[float, float, float]:
    """``(goal_reached, return_per_episode, reward_per_step)`` of a greedy ``steps``-step
    rollout of every env of ``env`` (loop.py's protocol): rate and mean return over the
    episodes that end within it (``nan`` if none does)."""
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(steps, policy=actor, break_when_any_done=False)
    reward = rollout["next", "reward"].squeeze(-1)  # [envs, steps]
    done = rollout["next", "done"].squeeze(-1)
    terminated = rollout["next", "terminated"].squeeze(-1)
    running = torch.zeros(reward.shape[0])
    returns, reached = [], []
    for t in range(reward.shape[1]):
        running += reward[:, t]
        for i in done[:, t].nonzero().flatten().tolist():
            returns.append(running[i].item())
            reached.append(bool(terminated[i, t]))
            running[i] = 0.0
    nan = float("nan")
    rate = sum(reached) / len(reached) if reached else nan
    ret = sum(returns) / len(returns) if returns else nan
    return rate, ret, reward.mean().item()


@torch.no_grad()
def balanced_eval(actor: QValueActor, env: EnvBase, goal_ids: tuple[int, ...]) -> dict[int, float]:
    """Goal-reached rate of ONE greedy episode per env, env ``i`` on goal
    ``goal_ids[i % len(goal_ids)]`` (random 3x3 start), per goal."""
    n = env.batch_size[0]
    goal = torch.tensor(goal_ids).repeat(-(-n // len(goal_ids)))[:n]
    td = env.reset(goal_id=goal)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(
            env.max_steps, policy=actor, tensordict=td, auto_reset=False, break_when_any_done=False
        )
    done = rollout["next", "done"].squeeze(-1)  # every first episode ends by max_steps
    first = done.int().argmax(-1)  # the step the first episode ends
    reached = rollout["next", "terminated"].squeeze(-1).gather(-1, first[:, None]).squeeze(-1)
    return {g: reached[goal == g].float().mean().item() for g in goal_ids}


def _check(name: str, ok: bool, allowed: str, value) -> None:
    if not ok:
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def train_dqn(
    variant: str = "hard",
    goals: str = "test",
    frames: int = 250_000,
    seed: int = 0,
    eval_every: int = 5_000,
    anneal_frames: int = 200_000,
    *,
    observation: str = "paper",
    max_steps: int = 25,
    num_envs: int = 64,
    frames_per_batch: int = 1_024,
    init_random_frames: int = 5_000,
    updates_per_batch: int = 32,
    batch_size: int = 256,
    lr: float = 1e-3,
    max_grad_norm: float | None = 10.0,
    gamma: float = 0.99,
    buffer_size: int = 100_000,
    eps_init: float = 1.0,
    eps_end: float = 0.1,
    target: str = "soft",
    tau: float = 0.01,
    target_period_frames: int = 25_000,
    double_dqn: bool = False,
    hidden: int = 64,
    eval_envs: int = 64,
    eval_steps: int = 100,
    log: Callable[[str], None] | None = print,
) -> dict:
    """Trains a stock DQN on Axes; the greedy learning curve and frames to 80 % goals.

    Returns a JSON-able dict: ``curve`` (``[frames, greedy_goal_reached,
    greedy_return_per_episode]`` at every evaluation), ``frames_to_80`` (the first
    evaluation's frames with goal-reached >= 0.8, or ``None``), ``final_goal_reached``,
    ``final_return``, ``wall_s``; also ``curve_balanced`` (``[frames, rate]``, one
    episode per eval env, goals round-robin), ``frames_to_80_balanced``,
    ``final_per_goal`` and ``settings``.

    Examples:
        >>> out = train_dqn(frames=2048, eval_every=1024, init_random_frames=1024,
        ...                 updates_per_batch=2, eval_envs=8, eval_steps=30, log=None)
        >>> [row[0] for row in out["curve"]], 0 <= out["final_goal_reached"] <= 1
        ([1024, 2048], True)
    """
    _check("variant", variant in VARIANTS, f"one of {VARIANTS}", variant)
    _check("goals", goals in GOAL_SETS, f"one of {GOAL_SETS}", goals)
    _check("observation", observation in OBSERVATIONS, f"one of {OBSERVATIONS}", observation)
    _check("target", target in ("soft", "hard"), "one of ('soft', 'hard')", target)
    for name, value in (("frames", frames), ("eval_every", eval_every), ("num_envs", num_envs)):
        _check(name, is_int(value) and value >= 1, "a positive integer", value)
    _check(
        "frames_per_batch",
        frames_per_batch % num_envs == 0,
        f"a multiple of num_envs ({num_envs}), as env.num_envs in the SF runs",
        frames_per_batch,
    )
    _check("batch_size", batch_size <= buffer_size, f"<= buffer_size ({buffer_size})", batch_size)
    _check(
        "eval_envs",
        eval_envs >= len(GOAL_IDS[goals]),
        f">= {len(GOAL_IDS[goals])} (one per goal of the set)",
        eval_envs,
    )
    settings = {k: v for k, v in locals().items() if k not in ("log", "name", "value")}
    torch.manual_seed(seed)

    # ---- the parts ---------------------------------------------------------------
    env = make_axes_env(variant, goals, observation, num_envs, seed, max_steps)
    eval_env = make_axes_env(
        variant, goals, observation, eval_envs, seed + EVAL_SEED_OFFSET, max_steps
    )
    actor = make_q_actor(env, variant, observation, hidden)
    explore = EGreedyModule(
        env.action_spec, eps_init=eps_init, eps_end=eps_end, annealing_num_steps=anneal_frames
    )
    policy = TensorDictSequential(actor, explore)
    loss_fn = DQNLoss(actor, delay_value=True, double_dqn=double_dqn)
    loss_fn.make_value_estimator(gamma=gamma)
    if target == "soft":
        updater = SoftUpdate(loss_fn, tau=tau)
    else:  # a period in frames, counted in updates as builders.make_target_updater does
        period = max(1, round(target_period_frames * updates_per_batch / frames_per_batch))
        updater = HardUpdate(loss_fn, value_network_update_interval=period)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=lr)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(buffer_size), batch_size=batch_size)
    total = -(-frames // frames_per_batch) * frames_per_batch  # whole batches
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total,
        auto_register_policy_transforms=False,  # a feed-forward policy: no InitTracker
    )
    recomputed = ("action_value", "chosen_action_value")  # the loss recomputes them

    def update(batch: TensorDictBase) -> None:  # one DQN step: TD(0) loss, clip, Adam, target
        loss = loss_fn(batch)["loss"]
        optim.zero_grad()
        loss.backward()
        if max_grad_norm is not None:
            nn.utils.clip_grad_norm_(loss_fn.parameters(), max_grad_norm)
        optim.step()
        updater.step()

    # ---- the loop: collect -> extend -> update -> evaluate ---------------------------
    t0 = time.perf_counter()
    done_frames, next_eval = 0, eval_every
    curve: list[list] = []
    curve_balanced: list[list] = []
    per_goal: dict[int, float] = {}
    for data in collector:
        done_frames += data.numel()
        explore.step(data.numel())
        buffer.extend(data.exclude(*recomputed).reshape(-1))
        if done_frames >= init_random_frames:
            for _ in range(updates_per_batch):
                update(buffer.sample())
        if done_frames >= next_eval or done_frames >= total:
            next_eval += eval_every
            rate, ret, per_step = greedy_eval(actor, eval_env, eval_steps)
            per_goal = balanced_eval(actor, eval_env, GOAL_IDS[goals])
            balanced = sum(per_goal.values()) / len(per_goal)
            curve.append([done_frames, rate, ret])
            curve_balanced.append([done_frames, balanced])
            if log is not None:
                log(
                    f"frames {done_frames} wall_s {time.perf_counter() - t0:.1f} "
                    f"eps {float(explore.eps):.3f} greedy_goal_reached {rate:.3f} "
                    f"greedy_return {ret:.2f} reward_per_step {per_step:.3f} "
                    f"balanced {balanced:.3f}"
                )
    collector.shutdown()

    def first_at(rows: list[list], level: float = 0.8) -> int | None:
        return next((row[0] for row in rows if row[1] >= level), None)

    return {
        "curve": curve,
        "frames_to_80": first_at(curve),
        "final_goal_reached": curve[-1][1],
        "final_return": curve[-1][2],
        "wall_s": round(time.perf_counter() - t0, 1),
        "curve_balanced": curve_balanced,
        "frames_to_80_balanced": first_at(curve_balanced),
        "final_per_goal": {str(g): r for g, r in per_goal.items()},
        "settings": settings,
    }


def main(argv: list[str] | None = None) -> dict:
    p = make_parser(__doc__)
    p.add_argument("--variant", default="hard", choices=VARIANTS)
    p.add_argument("--goals", default="test", choices=GOAL_SETS)
    p.add_argument("--observation", default="paper", choices=OBSERVATIONS)
    p.add_argument("--frames", type=int, default=250_000)
    add_seed(p, 0)
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--anneal-frames", type=int, default=200_000)
    p.add_argument("--eps-end", type=float, default=0.1)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--updates-per-batch", type=int, default=32)
    p.add_argument("--init-random-frames", type=int, default=5_000)
    p.add_argument("--target", default="soft", choices=("soft", "hard"))
    p.add_argument("--tau", type=float, default=0.01)
    p.add_argument("--target-period-frames", type=int, default=25_000)
    p.add_argument("--double-dqn", action="store_true")
    p.add_argument("--hidden", type=int, default=64)
    add_threads(p, None)
    args = p.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    out = train_dqn(
        args.variant,
        args.goals,
        args.frames,
        args.seed,
        args.eval_every,
        args.anneal_frames,
        observation=args.observation,
        eps_end=args.eps_end,
        lr=args.lr,
        batch_size=args.batch_size,
        updates_per_batch=args.updates_per_batch,
        init_random_frames=args.init_random_frames,
        target=args.target,
        tau=args.tau,
        target_period_frames=args.target_period_frames,
        double_dqn=args.double_dqn,
        hidden=args.hidden,
    )
    print("SUMMARY " + json.dumps(out), flush=True)
    return out


if __name__ == "__main__":
    main()
