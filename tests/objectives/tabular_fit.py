"""Training loops shared by the tabular multi-task tests (one-hot states, exact targets).

Not a test module: ``test_gpi_tabular.py`` and ``test_gpi_horizon.py`` import it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import SoftUpdate

from torchrl_sosf.modules import SFValueOperator
from torchrl_sosf.objectives import SecondOrderSFLoss, SFRewardLoss

Sampler = Callable[[int], tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]]


def fit_sfs(
    loss: SecondOrderSFLoss,
    sample: Sampler,
    rewards: torch.Tensor,
    terminal: torch.Tensor,
    *,
    num_actions: int,
    steps: int,
    lr: float,
    batch: int = 256,
) -> None:
    """Trains ``loss`` on one-hot transitions: Adam (cosine to 1e-4), soft targets (0.05).

    ``sample(batch) -> (task, s, a, s')`` draws the transitions; the reward of a
    sample is ``rewards[task, s']`` and reaching ``s'`` ends it if ``terminal[task, s']``.
    """
    num_states = rewards.shape[1]
    updater = SoftUpdate(loss, tau=0.05)
    optim = torch.optim.Adam([p for p in loss.parameters() if p.requires_grad], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, steps, eta_min=1e-4)
    eye = torch.eye(num_states)
    for _ in range(steps):
        task, s, a, s2 = sample(batch)
        term = terminal[task, s2].unsqueeze(-1)
        data = TensorDict(
            {
                "observation": eye[s],
                "action": nn.functional.one_hot(a, num_actions),
                "task_id": task,
                ("next", "observation"): eye[s2],
                ("next", "reward"): rewards[task, s2].float().unsqueeze(-1),
                ("next", "terminated"): term,
                ("next", "done"): term,
            },
            [batch],
        )
        out = loss(data)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        optim.zero_grad()
        total.backward()
        optim.step()
        sched.step()
        updater.step()


def fit_reward_row(op: SFValueOperator, reward_new: torch.Tensor, *, steps: int) -> int:
    """Fits one new reward row on ``reward_new[s']`` (``SFRewardLoss``, the rest frozen),
    from uniformly drawn states; returns its task id."""
    num_states = reward_new.shape[0]
    loss = SFRewardLoss(op, num_new_tasks=1, init_noise=0.01)
    row = op.reward.num_tasks - 1
    optim = torch.optim.Adam(loss.parameters(), lr=5e-2)
    eye = torch.eye(num_states)
    for _ in range(steps):
        s2 = torch.randint(num_states, (256,))
        data = TensorDict(
            {
                ("next", "observation"): eye[s2],
                ("next", "reward"): reward_new[s2].float().unsqueeze(-1),
                ("next", "task_id"): torch.full((256,), row),
            },
            [256],
        )
        optim.zero_grad()
        loss(data)["loss_reward"].backward()
        optim.step()
    return row
