"""Independent control for Doom: a stock TorchRL DQN on the same env, budget and evaluation.

Nothing of this project's learning code is used: TorchRL's ``DQNLoss``, a ``QValueActor`` over
TorchRL's ``ConvNet`` + ``MLP``, ``EGreedyModule``, ``HardUpdate``, ``Collector`` and a
``TensorDictReplayBuffer``. What it shares with ``examples/train_doom.py`` is what defines the
task and the budget, read from a run's ``config.yaml`` (``--run-config``; default: the
``preset=cpu`` values): the env (``builders.make_env``: 4 games in one ``DoomBatchEnv``,
300-step episodes, the terminal frame, the spawn curriculum applied after every batch), the
frames, updates per batch, batch size, learning rate, epsilon schedule, target period, buffer
size, gamma, Double DQN targets and n-step returns (``loss.gamma``, ``loss.double_q``,
``loss.n_steps``: TorchRL's ``MultiStep`` on each batch, read by ``DQNLoss``'s TD(0)
estimator through ``steps_to_next_obs``, with the terminal flag of ``s_{t+k}``, see
``multi_step``) and the greedy
evaluation (``evaluate_policy``: the full task, no curriculum; ``--eval-spawn near``: the
goal near the agent, the curriculum's first limit).
``exploration.kind=ez_greedy`` holds random actions as the SF run would (the project's
``EzGreedyModule``, a subclass of TorchRL's ``EGreedyModule``); the default is ``EGreedyModule``.
``--terminal-fraction`` replays goal steps as ``buffer.terminal_fraction`` does
(``RareEventSampler``; default: the run config's). ``buffer.frame_once`` (on in
``preset=cpu``) stores each frame once (``FrameOnceReplayBuffer``: the same batches).

The network (``--net``): ``sf`` (default), the conv stack of the second-order SF model of
``preset=cpu`` ((16, 8x8, stride 4), (32, 4x4, stride 2)) and one hidden layer of 256; or
``nature``, the DQN Nature network ((32, 8x8, 4), (64, 4x4, 2), (64, 3x3, 1), 512 hidden;
not timed or run here beyond a smoke run); or ``sf_readout``, the SF agent's read-out with a
Q output (the ``sf`` conv stack, a 32-wide ReLU layer as phi, the psi head's two 64-wide
ReLU layers, then Q): a DQN with the SF model's bottleneck, which separates what the
architecture costs from what the SF losses cost.

If this control does not learn the task in the budget either, the budget or the env setting,
not the SF models, is the first suspect; if it does, the SF models are.

    python benchmarks/doom_dqn_control.py                                   # preset=cpu budget
    python benchmarks/doom_dqn_control.py --run-config runs/doom_cpu_so_seed0/config.yaml
    python benchmarks/doom_dqn_control.py collector.total_frames=50000 --terminal-fraction 0

Every evaluation prints one line (frames, wall, epsilon, greedy goal-reached rate and return
per episode, training goal-reached rate); the last line is a JSON summary.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep
from torchrl.modules import MLP, ConvNet, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate

from torchrl_sosf.data import FrameOnceReplayBuffer, RareEventSampler
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.cli import compose_config
from torchrl_sosf.experiments.episodes import EpisodeReturns
from torchrl_sosf.experiments.loop import evaluate_policy, to_config
from torchrl_sosf.modules import EzGreedyModule

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402

# conv channels, kernels, strides, hidden widths of the Q head, the head's activation
NETS = {
    "sf": ([16, 32], [8, 4], [4, 2], [256], nn.Tanh),
    "nature": ([32, 64, 64], [8, 4, 3], [4, 2, 1], [512], nn.Tanh),
    # the SF agent's read-out (preset=cpu) with a Q output: conv -> 32-wide ReLU phi ->
    # two 64-wide ReLU layers (the psi head's) -> Q; separates architecture from losses
    "sf_readout": ([16, 32], [8, 4], [4, 2], [32, 64, 64], nn.ReLU),
}


# TorchRL's MultiStep moves every ("next", ...) entry to the window's last step except the
# done keys: ("next", "terminated") stays the flag of s_{t+1}, so DQNLoss's TD(0) target
# would bootstrap from the goal's terminal frame for the n - 1 steps before each goal
# (docs/faq.md, "MultiStep with DQNLoss"). A copy of the flag under another key is moved
# with the observations, and the loss reads that one (``loss_fn.set_keys``).
N_STEP_TERMINATED = "n_step_terminated"

# buffer.frame_once with MultiStep: ("next", "pixels") is s_{t+k}, so the one-step s' (the
# frames the buffer stores once) is kept under this key and s_{t+k} is rebuilt from it
ONE_STEP_PIXELS = "pixels_one_step_next"


def multi_step(data: TensorDictBase, n_step: MultiStep) -> TensorDictBase:
    """``n_step(data)`` plus ``("next", N_STEP_TERMINATED)``: whether ``s_{t+k}`` is terminal.

    ``("next", "terminated")`` and ``("next", "done")`` stay the one-step flags (the
    episode count and ``RareEventSampler`` read them); ``data`` itself is not changed.
    """
    data = data.clone(False)
    data["next", N_STEP_TERMINATED] = data["next", "terminated"]
    return n_step(data)


class Pixels(nn.Module):
    """uint8 pixels -> float in [0, 1], as the SF pixel encoder reads them."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.float().div(255)


def build_learner(cfg, env, net: str = "sf"):
    """``(actor, loss_fn, target_updater, optimiser)`` of the control for the run config
    ``cfg`` and ``env``: a ``QValueActor`` over ``NETS[net]``, TorchRL's ``DQNLoss`` (Double
    DQN targets and gamma as ``cfg.loss``; ``loss.n_steps > 1``: terminated read at
    ``N_STEP_TERMINATED``), ``HardUpdate`` every ``target.period_frames`` and Adam."""
    channels = env.observation_spec["pixels"].shape[-3]
    num_actions = env.action_spec.shape[-1]
    cells, kernels, strides, head, activation = NETS[net]
    q_net = nn.Sequential(
        Pixels(),
        ConvNet(in_features=channels, num_cells=cells, kernel_sizes=kernels, strides=strides),
        MLP(out_features=num_actions, num_cells=head, activation_class=activation),
    )
    q_net(torch.zeros(1, *env.observation_spec["pixels"].shape, dtype=torch.uint8))  # lazy
    actor = QValueActor(q_net, in_keys=["pixels"], spec=env.action_spec)
    # Double DQN targets and gamma as the run config's loss (preset=cpu: both on, gamma 0.95)
    loss_fn = DQNLoss(actor, delay_value=True, loss_function="l2", double_dqn=cfg.loss.double_q)
    loss_fn.make_value_estimator(gamma=cfg.loss.gamma)
    if cfg.loss.n_steps > 1:  # no bootstrap from a terminal s_{t+k} (see multi_step)
        loss_fn.set_keys(terminated=N_STEP_TERMINATED)
    updates_per_frame = cfg.optim.updates_per_batch / cfg.collector.frames_per_batch
    target = HardUpdate(
        loss_fn, value_network_update_interval=round(cfg.target.period_frames * updates_per_frame)
    )
    optim = torch.optim.Adam(loss_fn.parameters(), lr=cfg.optim.lr)
    return actor, loss_fn, target, optim


def dqn_update(loss_fn, optim, target, batch, max_grad_norm: float | None) -> None:
    """One update of the control: ``DQNLoss`` -> backward -> clipping -> Adam -> target."""
    loss = loss_fn(batch)["loss"]
    optim.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(loss_fn.parameters(), max_grad_norm or math.inf)
    optim.step()
    target.step()


def build_buffer(cfg, fraction: float, n_step: MultiStep | None) -> TensorDictReplayBuffer:
    """The control's replay buffer: ``buffer.size`` transitions, ``optim.batch_size`` a
    sample, ``fraction`` of each batch among the terminated ones (``RareEventSampler``), each
    frame stored once with ``buffer.frame_once`` (``FrameOnceReplayBuffer``)."""
    sampler = RareEventSampler(fraction=fraction) if fraction > 0 else None
    parts = dict(
        storage=LazyTensorStorage(cfg.buffer.size), sampler=sampler, batch_size=cfg.optim.batch_size
    )
    if cfg.buffer.frame_once:  # each frame stored once, the stacks rebuilt when sampled
        # with MultiStep, ("next", "pixels") is s' of transition t + k - 1 (ONE_STEP_PIXELS)
        keys = {
            "next_key": ONE_STEP_PIXELS,
            "shifted_keys": {("next", "pixels"): "steps_to_next_obs"},
        }
        return FrameOnceReplayBuffer(**parts, **({} if n_step is None else keys))
    return TensorDictReplayBuffer(**parts)


def to_buffer(data: TensorDictBase, n_step: MultiStep | None, frame_once: bool) -> TensorDictBase:
    """What the control's buffer stores of a collected batch ``data`` (flattened)."""
    if n_step is not None and frame_once:  # the one-step s' (see ONE_STEP_PIXELS)
        data[ONE_STEP_PIXELS] = data["next", "pixels"]
    # MultiStep returns a copy whose "next" entries are the n-step ones: data stays one-step
    return (data if n_step is None else multi_step(data, n_step)).reshape(-1)


def main(argv=None) -> list[dict]:
    p = make_parser(__doc__)
    p.add_argument("--run-config", default=None, help="a train_doom run's config.yaml")
    p.add_argument("--terminal-fraction", type=float, default=None)
    add_seed(p, 0)
    p.add_argument(
        "--eval-spawn",
        choices=("full", "near"),
        default="full",
        help="the greedy evaluation's task: the full one, or the goal near the agent",
    )
    p.add_argument("--net", default="sf", choices=tuple(NETS))
    p.add_argument(
        "--final-eval-steps",
        type=int,
        default=0,
        help="after training, play the greedy policy this many steps per game on the full "
        "task with each --final-eval-seeds (as doom_checkpoint_probe.py --greedy-spawn full "
        "--eval-steps N plays an SF checkpoint); 0: no final evaluation",
    )
    p.add_argument("--final-eval-seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--final-eval-games", type=int, default=4)
    p.add_argument(
        "overrides", nargs="*", help="dotted config overrides, e.g. collector.total_frames=50000"
    )
    args = p.parse_args(argv)
    if args.run_config is None:
        # the resolved preset=cpu config of examples/train_doom.py
        configs = os.path.join(
            os.path.dirname(os.path.abspath(__file__)), "..", "examples", "configs"
        )
        cfg = compose_config(configs, "train_doom", ["preset=cpu", *args.overrides])
    else:
        from omegaconf import OmegaConf

        saved = OmegaConf.load(args.run_config)
        cfg = to_config(OmegaConf.merge(saved, OmegaConf.from_dotlist(args.overrides)))
    if cfg.env.name != "doom":
        raise SystemExit(f"--run-config must be a Doom run, got env.name={cfg.env.name!r}")
    frames_total = cfg.collector.total_frames
    fraction = (
        cfg.buffer.terminal_fraction if args.terminal_fraction is None else args.terminal_fraction
    )
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    env = builders.make_env(cfg.env, seed=args.seed)
    eval_env = builders.make_env(cfg.env, num_envs=cfg.eval.num_envs, seed=args.seed + 10_000)
    if args.eval_spawn == "near":  # the curriculum's first limit, for every evaluation
        builders.apply_spawn_curriculum(cfg.env, eval_env, 0)
    actor, loss_fn, target, optim = build_learner(cfg, env, args.net)
    schedule = dict(
        eps_init=cfg.exploration.eps_init,
        eps_end=cfg.exploration.eps_end,
        annealing_num_steps=cfg.exploration.annealing_frames,
    )
    if cfg.exploration.kind == "ez_greedy":  # the run's exploration, if it held its actions
        explore = EzGreedyModule(
            env.action_spec,
            **schedule,
            mu=cfg.exploration.ez_mu,
            max_duration=cfg.exploration.ez_max_duration,
        )
    elif cfg.exploration.kind == "egreedy":
        explore = EGreedyModule(env.action_spec, **schedule)
    else:
        raise SystemExit(
            f"exploration.kind must be 'egreedy' or 'ez_greedy' for the DQN control (it has "
            f"no Lambda); got {cfg.exploration.kind!r}"
        )
    # loss.n_steps > 1: n-step targets, as the SF run's loss_q (the stock TorchRL way)
    n_step = None if cfg.loss.n_steps == 1 else MultiStep(cfg.loss.gamma, cfg.loss.n_steps)
    fpb = cfg.collector.frames_per_batch
    buffer = build_buffer(cfg, fraction, n_step)
    builders.apply_spawn_curriculum(cfg.env, env, 0)
    collector = Collector(
        env,
        TensorDictSequential(actor, explore),
        frames_per_batch=fpb,
        total_frames=frames_total,
        auto_register_policy_transforms=False,  # the env as train_doom.py builds it
    )
    settings = {
        "frames": frames_total,
        "updates_per_batch": cfg.optim.updates_per_batch,
        "frames_per_batch": fpb,
        "batch_size": cfg.optim.batch_size,
        "lr": cfg.optim.lr,
        "gamma": cfg.loss.gamma,
        "double_dqn": cfg.loss.double_q,
        "n_steps": cfg.loss.n_steps,
        "target_period_frames": cfg.target.period_frames,
        "exploration": cfg.exploration.kind,
        "eps": [cfg.exploration.eps_init, cfg.exploration.eps_end],
        "annealing_frames": cfg.exploration.annealing_frames,
        "buffer": cfg.buffer.size,
        "frame_once": cfg.buffer.frame_once,
        "terminal_fraction": fraction,
        "terminal_frame": cfg.env.terminal_frame,
        "curriculum": [cfg.env.goal_distance_start, cfg.env.goal_distance_frames],
        "goal_distance_metric": cfg.env.goal_distance_metric,
        "door_mode": cfg.env.door_mode,
        "num_envs": cfg.env.num_envs,
        "net": args.net,
        "eval_spawn": args.eval_spawn,
        "seed": args.seed,
    }
    print("settings " + json.dumps(settings), flush=True)
    t0 = time.perf_counter()
    frames, updates, next_eval = 0, 0, cfg.eval.interval_frames
    episodes = EpisodeReturns(window=cfg.metric_window)
    history: list[dict] = []
    for data in collector:
        frames += data.numel()
        builders.apply_spawn_curriculum(cfg.env, env, frames)
        explore.step(data.numel())
        episodes.update(data)
        buffer.extend(to_buffer(data, n_step, cfg.buffer.frame_once))
        if frames >= cfg.collector.init_random_frames:
            for _ in range(cfg.optim.updates_per_batch):
                dqn_update(loss_fn, optim, target, buffer.sample(), cfg.optim.max_grad_norm)
                updates += 1
        if frames >= next_eval or frames >= frames_total:
            next_eval += cfg.eval.interval_frames
            result = evaluate_policy(actor, eval_env, cfg.eval.steps)
            row = {
                "frames": frames,
                "updates": updates,
                "wall_s": round(time.perf_counter() - t0, 1),
                "eps": round(float(explore.eps), 3),
                "greedy_reached": round(result.goal_reached, 3),
                "greedy_return": round(result.episode_return, 2),
                "train_reached": round(episodes.goal_rate(), 3),
                "train_return": round(episodes.mean(), 2),
            }
            history.append(row)
            print(" ".join(f"{k} {v}" for k, v in row.items()), flush=True)
    collector.shutdown()
    env.close()
    eval_env.close()
    final = {}
    if args.final_eval_steps > 0:
        final = final_greedy(
            actor, cfg, args.final_eval_steps, args.final_eval_seeds, args.final_eval_games
        )
        print("final_eval " + json.dumps(final), flush=True)
    print("summary " + json.dumps({**history[-1], **final, "settings": settings}), flush=True)
    return history


@torch.no_grad()
def final_greedy(actor, cfg, steps: int, seeds: list[int], games: int) -> dict:
    """The greedy policy on the full task (no spawn curriculum): ``games`` games played
    ``steps`` steps with each env seed; goals reached and episodes ended, per seed and in
    all (the episodes ``doom_checkpoint_probe.py`` counts for an SF checkpoint)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    per_seed = []
    for seed in seeds:
        env = builders.make_env(cfg.env, num_envs=games, seed=seed)
        try:
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                rollout = env.rollout(steps, policy=actor, break_when_any_done=False)
        finally:
            env.close()
        reached = int((rollout["next", "reward"] > 1).sum())
        ended = int(rollout["next", "done"].sum())
        per_seed.append({"seed": seed, "reached": reached, "ended": ended})
    reached, ended = sum(r["reached"] for r in per_seed), sum(r["ended"] for r in per_seed)
    return {
        "final_greedy_reached": reached,
        "final_greedy_ended": ended,
        "final_greedy_rate": round(reached / ended, 3) if ended else None,
        "final_greedy_per_seed": per_seed,
    }


if __name__ == "__main__":
    main()
