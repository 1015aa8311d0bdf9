"""Independent control for Reacher: a small stock TorchRL DQN trained online on ReacherEnv.

Nothing of this project's learning code is used: TorchRL's ``DQNLoss``, a ``QValueActor`` over an
``MLP``, ``EGreedyModule``, ``Collector`` and a ``TensorDictReplayBuffer``. If this control does
not learn an env setting, the setting (not the SF models) is the first suspect. The env settings
are CLI arguments, so the paper-literal env and the learnable preset can be compared:

    # the learnable setting of examples/configs/env/reacher.yaml
    MUJOCO_GL=egl python benchmarks/reacher_dqn_control.py --action-repeat 3 \\
        --observation-norm centred --observe-mocap
    # the paper-literal env (1 cm per step, raw metres, hidden mocap target)
    MUJOCO_GL=egl python benchmarks/reacher_dqn_control.py

Every ``--eval-every`` frames it prints the GREEDY policy's goal-reached rate (an episode reaches
its goal when it terminates within ``max_steps``) and return per episode, on the goals it trains
on (``--goals train``, or the transfer test goals with ``--goals test``: the from-scratch control
of ``examples/transfer_benchmark.py preset=reacher``): ``reset``, from the reset state (one
episode per goal: the env is deterministic), and ``nudged``, from starts moved by 1-5 uniform
random actions (counted in the episode's steps). The last line is a summary: frames, wall,
greedy goal-reached rates, returns.

    # the DQN from scratch on the test goals, at the transfer benchmark's settings
    MUJOCO_GL=egl python benchmarks/reacher_dqn_control.py --goals test --action-repeat 3 \
        --observation-norm centred --observe-mocap --frames 200000 --eval-every 10000 \
        --init-random-frames 1024 --anneal-frames 50000
"""

from __future__ import annotations

import json
import os
import sys
import time

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_sosf.envs.reacher import ReacherEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ReacherEnvConfig

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402


def make_env(args, batch, seed, goals="train") -> ReacherEnv:
    """The ``ReacherEnv`` of an SF run with these settings (``builders.make_env``; plain, as
    ``max_restarts=0``: no ``RestartingEnv`` around it)."""
    cfg = ReacherEnvConfig(
        variant=args.variant,
        goals=goals,
        max_steps=args.max_steps,
        action_repeat=args.action_repeat,
        action_scale=args.action_scale,
        observation_norm=args.observation_norm,
        observe_mocap=args.observe_mocap,
        max_restarts=0,
    )
    return builders.make_env(cfg, num_envs=batch, seed=seed)


def goal_ids(goals: str) -> torch.Tensor:
    """The ids of ReacherEnv's ``"train"`` or ``"test"`` goal set."""
    return torch.tensor(ReacherEnv.train_goal_ids if goals == "train" else ReacherEnv.test_goal_ids)


def nudged_episodes(ids: torch.Tensor, k: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The nudged evaluation's ``k`` goals (``ids`` cycled) and nudges (1-5 random steps)."""
    goals = ids.repeat((k + len(ids) - 1) // len(ids))[:k]
    nudges = torch.randint(1, 6, (k,), generator=torch.Generator().manual_seed(seed))
    return goals, nudges


@torch.no_grad()
def greedy_eval(actor, env: ReacherEnv, goal_ids: torch.Tensor, nudges: torch.Tensor, seed: int):
    """Goal-reached rate and mean return per episode of ``actor`` (greedy), one episode per element.

    Element ``i`` starts at goal ``goal_ids[i]`` and first takes ``nudges[i]`` uniform random
    actions (its episode's first steps; their rewards count), then follows the greedy policy.
    """
    gen = torch.Generator().manual_seed(seed)
    n = env.batch_size[0]
    td = env.reset(goal_id=goal_ids)
    done = torch.zeros(n, dtype=torch.bool)
    reached = torch.zeros(n, dtype=torch.bool)
    ret = torch.zeros(n)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(env.max_steps):
            td = actor(td)
            rand = torch.randint(env.NUM_ACTIONS, (n,), generator=gen)
            rand = torch.nn.functional.one_hot(rand, env.NUM_ACTIONS)
            td["action"] = torch.where((t < nudges)[:, None], rand, td["action"])
            nxt = env.step(td)["next"]
            live = ~done
            ret += torch.where(live, nxt["reward"].squeeze(-1), 0.0)
            reached |= live & nxt["terminated"].squeeze(-1)
            done |= nxt["done"].squeeze(-1)
            if done.all():
                break
            td = nxt.exclude("reward", "done", "terminated", "truncated")
    return reached.float().mean().item(), ret.mean().item()


def main(argv=None):
    p = make_parser(__doc__)
    p.add_argument("--variant", default="hard", choices=("easy", "hard"))
    p.add_argument("--goals", default="train", choices=("train", "test"))
    p.add_argument("--max-steps", type=int, default=150)
    p.add_argument("--action-repeat", type=int, default=1)
    p.add_argument("--action-scale", type=float, default=0.01)
    p.add_argument("--observation-norm", default="none")
    p.add_argument("--observe-mocap", action="store_true")
    p.add_argument("--frames", type=int, default=150_000)
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--frames-per-batch", type=int, default=512)
    p.add_argument("--frames-per-update", type=int, default=8)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--eps-end", type=float, default=0.05)
    p.add_argument("--anneal-frac", type=float, default=0.5)
    p.add_argument(
        "--anneal-frames", type=int, default=None, help="epsilon's annealing (over --anneal-frac)"
    )
    p.add_argument("--init-random-frames", type=int, default=5_000)
    p.add_argument("--eval-every", type=int, default=25_000)
    p.add_argument("--nudged-episodes", type=int, default=32)
    add_seed(p, 0)
    args = p.parse_args(argv)
    if args.anneal_frames is not None and args.anneal_frames < 1:
        p.error(f"--anneal-frames must be >= 1 frame, got {args.anneal_frames}")
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    env = make_env(args, args.num_envs, args.seed, args.goals)
    ids = goal_ids(args.goals)
    k = args.nudged_episodes
    eval_reset = make_env(args, len(ids), args.seed + 1000, args.goals)
    eval_nudged = make_env(args, k, args.seed + 2000, args.goals)
    nudged_goals, nudges = nudged_episodes(ids, k, args.seed)

    obs_dim = env.observation_spec["observation"].shape[-1]
    num_actions = env.action_spec.shape[-1]
    actor = QValueActor(
        MLP(obs_dim, num_actions, num_cells=[args.hidden, args.hidden]), spec=env.action_spec
    )
    explore = EGreedyModule(
        env.action_spec,
        eps_init=1.0,
        eps_end=args.eps_end,
        annealing_num_steps=args.anneal_frames or int(args.frames * args.anneal_frac),
    )
    policy = TensorDictSequential(actor, explore)
    loss_fn = DQNLoss(actor, delay_value=True)
    loss_fn.make_value_estimator(gamma=args.gamma)
    updater = SoftUpdate(loss_fn, tau=args.tau)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=args.lr)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(args.frames), batch_size=args.batch_size
    )
    collector = Collector(
        env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames
    )

    print(f"settings {json.dumps(vars(args))}")
    t0 = time.perf_counter()
    frames, next_eval, credit = 0, args.eval_every, 0.0
    ep_returns: list[float] = []
    ep_reached: list[bool] = []
    running = torch.zeros(args.num_envs)
    history = []
    for data in collector:
        frames += data.numel()
        buffer.extend(data.reshape(-1))
        explore.step(data.numel())
        # training episodes (with exploration): return and success, time-major
        rew = data["next", "reward"].squeeze(-1)
        done = data["next", "done"].squeeze(-1)
        term = data["next", "terminated"].squeeze(-1)
        for t in range(rew.shape[1]):
            running += rew[:, t]
            for i in torch.nonzero(done[:, t]).flatten().tolist():
                ep_returns.append(running[i].item())
                ep_reached.append(bool(term[i, t]))
                running[i] = 0.0
        if frames >= args.init_random_frames:
            credit += data.numel() / args.frames_per_update
            while credit >= 1:
                credit -= 1
                loss_td = loss_fn(buffer.sample())
                loss = loss_td["loss"]
                optim.zero_grad()
                loss.backward()
                optim.step()
                updater.step()
        if frames >= next_eval or frames >= args.frames:
            next_eval += args.eval_every
            zeros = torch.zeros(len(ids))
            r_reset, g_reset = greedy_eval(actor, eval_reset, ids, zeros, 0)
            r_nudge, g_nudge = greedy_eval(actor, eval_nudged, nudged_goals, nudges, args.seed)
            last = slice(-100, None)
            tr_ret = sum(ep_returns[last]) / max(len(ep_returns[last]), 1)
            tr_succ = sum(ep_reached[last]) / max(len(ep_reached[last]), 1)
            row = {
                "frames": frames,
                "wall_s": round(time.perf_counter() - t0, 1),
                "eps": round(float(explore.eps), 3),
                "greedy_reached_reset": r_reset,
                "greedy_return_reset": round(g_reset, 2),
                "greedy_reached_nudged": r_nudge,
                "greedy_return_nudged": round(g_nudge, 2),
                "train_reached_last100": round(tr_succ, 3),
                "train_return_last100": round(tr_ret, 2),
            }
            history.append(row)
            print(" ".join(f"{k} {v}" for k, v in row.items()), flush=True)
    collector.shutdown()
    print("summary " + json.dumps({**history[-1], "settings": vars(args)}))
    return history


if __name__ == "__main__":
    main()
