"""Where the greedy transfer policies end on the test goals (one seed's runs of run_gpi.sh).

python docs/results/gpi/diagnose.py RUNS/seed0 transfer_second_order_gpistop ...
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
    c["loss"]["terminal"] = c["loss"].get("terminal") or "stop"  # runs of a draft wrote None
    cfg = to_config(c)
    env = AxesEnv(batch_size=(256,), variant="hard", goals="test", seed=5)
    model = builders.make_model(cfg, env)
    if model.num_policies is not None:
        model.reward.add_tasks(8 - model.reward.num_tasks)
    model.load_state_dict(st["model"])
    actor = builders.make_actor(cfg, model)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        ro = env.rollout(25, actor, break_when_any_done=True)
    pos = ro["next", "position"][:, -1]
    g = env.goal_positions
    d = torch.cdist(pos, g)  # [B, 8]
    tid = ro["goal_id"][:, 0]
    d_test = d[torch.arange(len(tid)), tid]
    nearest = d.argmin(-1)
    print(
        f"{name}: reached {ro['next', 'terminated'].any(1).float().mean():.2f}; final dist to own test goal {d_test.mean():.2f}; "
        f"ends nearest a train goal {(nearest < 4).float().mean():.2f}"
    )
    if "gpi_index" in ro.keys():
        gi = ro["gpi_index"].gather(-1, ro["action"].argmax(-1, keepdim=True)).squeeze(-1)
        print(
            "  policy used (share of steps):",
            torch.bincount(gi.flatten(), minlength=4)
            .float()
            .div(gi.numel())
            .round(decimals=2)
            .tolist(),
        )
print("goals", env.goal_positions.tolist())
