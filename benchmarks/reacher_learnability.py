"""Offline learnability check on Reacher-hard: is the task hard for value learning in general?

Collects transitions with the scripted reach (``ReacherEnv.greedy_action``) under
epsilon-greedy noise, so the data holds many successful reaches, then trains either
TorchRL's stock ``DQNLoss`` on an MLP or the SF model of the Reacher preset on that
fixed buffer, and reports the greedy policy's return per episode every few thousand
updates. Results are in docs/results/reacher/README.md.

    MUJOCO_GL=egl python benchmarks/reacher_learnability.py --learner dqn
    MUJOCO_GL=egl python benchmarks/reacher_learnability.py --learner sf --updates 5000
"""

from __future__ import annotations

import os
import sys
import time

import torch
from omegaconf import OmegaConf
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_sosf.envs.reacher import ReacherEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import TrainConfig, env_config
from torchrl_sosf.experiments.episodes import EpisodeReturns

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import make_parser  # noqa: E402


def collect(steps: int, eps: float, num_envs: int = 8) -> TensorDictReplayBuffer:
    env = ReacherEnv((num_envs,), "hard", seed=0)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(steps * num_envs), batch_size=256)
    td = env.reset()
    for _ in range(steps):
        scripted, uniform = env.greedy_action(), env.action_spec.rand()
        td["action"] = torch.where(torch.rand(num_envs, 1) < eps, uniform, scripted)
        out, td = env.step_and_maybe_reset(td)
        buffer.extend(out.clone())
    env.close()
    return buffer


@torch.no_grad()
def greedy_return(policy, env: ReacherEnv) -> float:
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(300, policy, break_when_any_done=False)
    returns = EpisodeReturns(window=rollout.numel())
    returns.update(rollout)
    return returns.mean()


def make_learner(kind: str, env: ReacherEnv):
    if kind == "dqn":
        spec = env.full_action_spec["action"]
        model = QValueActor(MLP(in_features=6, out_features=9, num_cells=[64, 64]),
                            in_keys=["observation"], spec=spec)  # fmt: skip
        loss = DQNLoss(model, action_space=spec, delay_value=True)
        loss.make_value_estimator(gamma=0.99)
        return model, loss, SoftUpdate(loss, tau=0.01)
    # the Reacher preset's second-order model (examples/configs/env/reacher.yaml)
    cfg = OmegaConf.structured(TrainConfig(env=env_config("reacher")))
    for key, value in [("model.z_factor", 2), ("model.num_hidden", 1)]:
        OmegaConf.update(cfg, key, value)
    cfg = OmegaConf.to_object(cfg)
    model = builders.make_model(cfg, env)
    loss = builders.make_loss(cfg, model)
    return model, loss, builders.make_target_updater(cfg, loss)


def main() -> None:
    parser = make_parser(__doc__)
    parser.add_argument("--learner", choices=("dqn", "sf"), default="dqn")
    parser.add_argument("--steps", type=int, default=12_000, help="collection steps of 8 envs")
    parser.add_argument("--eps", type=float, default=0.5, help="noise on the scripted reach")
    parser.add_argument("--updates", type=int, default=10_000)
    parser.add_argument("--every", type=int, default=5_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)

    buffer = collect(args.steps, args.eps)
    eval_env = ReacherEnv((8,), "hard", seed=1)
    model, loss, updater = make_learner(args.learner, eval_env)
    print(f"{len(buffer)} transitions; random policy: -42 per episode, scripted: -6.4")
    optim = torch.optim.Adam(loss.parameters(), lr=5e-4)
    start = time.perf_counter()
    for update in range(1, args.updates + 1):
        out = loss(buffer.sample())
        total = sum(v for k, v in out.items() if k.startswith("loss"))
        optim.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(loss.parameters(), 10.0)
        optim.step()
        updater.step()
        if update % args.every == 0:
            print(
                f"{args.learner} {update} updates: greedy return "
                f"{greedy_return(model, eval_env):.2f} per episode "
                f"({time.perf_counter() - start:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
