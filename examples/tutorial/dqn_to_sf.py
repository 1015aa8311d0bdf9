"""The tutorial script: examples/tutorial/dqn_stock.py with `DQNLoss` swapped for `SecondOrderSFLoss`.

docs/tutorial_dqn_to_sf.md walks through the diff; tests/examples/test_tutorial.py checks that
the two files differ by exactly that diff and that this script runs.

    python examples/tutorial/dqn_to_sf.py --total-frames 100000
"""

import argparse
import collections

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import SoftUpdate

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.modules import make_sf_mlp
from torchrl_sosf.objectives import SecondOrderSFLoss

parser = argparse.ArgumentParser()
parser.add_argument("--total-frames", type=int, default=300_000)
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
torch.manual_seed(args.seed)
torch.set_num_threads(1)

env = AxesEnv(batch_size=(64,), variant="hard", seed=args.seed)
obs_dim, num_actions = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
# an SFValueOperator: writes action_value / action / chosen_action_value, like QValueActor
model = make_sf_mlp(obs_dim, num_actions, feature_dim=8, beta=1.0)
anneal = args.total_frames * 5 // 6
explore = EGreedyModule(env.action_spec, eps_end=0.1, annealing_num_steps=anneal)
policy = TensorDictSequential(model, explore)

# loss_psi + loss_lambda + loss_reward + loss_reconstruction, all picked up below
loss_fn = SecondOrderSFLoss(model, gamma=0.99)
updater = SoftUpdate(loss_fn, tau=0.01)
optim = torch.optim.Adam(loss_fn.parameters(), lr=1e-3)
buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=256)
collector = Collector(env, policy, frames_per_batch=1024, total_frames=args.total_frames)

window = collections.deque(maxlen=1000)  # the paper's metric: mean reward of the last 1000 steps
for i, data in enumerate(collector):
    buffer.extend(data.reshape(-1))
    explore.step(data.numel())
    window.extend(data["next", "reward"].transpose(0, 1).flatten().tolist())  # time-major
    if len(buffer) < 5_000:
        continue
    for _ in range(32):
        loss_td = loss_fn(buffer.sample())
        loss = sum(v for k, v in loss_td.items() if k.startswith("loss"))
        optim.zero_grad()
        loss.backward()
        optim.step()
        updater.step()
    if i % 50 == 0:
        score = sum(window) / len(window)
        print(f"frames {(i + 1) * 1024:>8}  reward/step {score:.3f}  loss {loss.item():.4f}")
collector.shutdown()
print(f"score (mean reward per step, last 1000 steps): {sum(window) / len(window):.3f}")
