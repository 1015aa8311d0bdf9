"""Where the greedy transfer policies end on the test goals (one seed's runs of gpi_run.sh).

python benchmarks/gpi_diagnose.py RUNS/seed0 transfer_second_order_gpistop ...
"""

import sys

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.loop import to_config

for name in sys.argv[2:]:
    st = torch.load(f"{sys.argv[1]}/{name}/checkpoint.pt", weights_only=False)
    c = st["config"]
    cfg = to_config(c)
    env = AxesEnv(batch_size=(256,), variant="hard", goals="test", seed=5)
    model = builders.make_model(cfg, env)
    if model.num_policies is not None:
        model.reward.add_tasks(8 - model.reward.num_tasks)
    model.load_state_dict(st["model"])
    actor = builders.make_actor(cfg, model)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        ro = env.rollout(25, actor, break_when_any_done=False)  # one episode per env
    done = ro["next", "done"][..., 0]  # [B, 25]; the last step is done (time limit)
    first = done.float().argmax(1)  # each env's first episode ends there
    rows = torch.arange(len(first))
    pos = ro["next", "position"][rows, first]
    reached = ro["next", "terminated"][rows, first, 0]
    d = torch.cdist(pos, env.goal_positions)  # [B, 8]
    tid = ro["goal_id"][:, 0]
    nearest = d.argmin(-1)
    print(
        f"{name}: reached {reached.float().mean():.2f}; final dist to own test goal "
        f"{d[rows, tid].mean():.2f}; ends nearest a train goal {(nearest < 4).float().mean():.2f}"
    )
    if "gpi_index" in ro.keys():
        gi = ro["gpi_index"].gather(-1, ro["action"].argmax(-1, keepdim=True)).squeeze(-1)
        gi = gi[torch.arange(gi.shape[1]) <= first[:, None]]  # the first episodes' steps
        share = torch.bincount(gi.flatten(), minlength=4).float().div(gi.numel())
        print("  policy used (share of steps):", [f"{v:.2f}" for v in share.tolist()])
print("goals", env.goal_positions.tolist())
