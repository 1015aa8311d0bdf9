"""GPI to a goal no training policy visits: the horizon decides (docs/concepts.md).

A bounded 9 x 9 lattice like Axes (walls at +-4): four training tasks end at the
axis goals ``(+-3, 0)``, ``(0, +-3)``, the new task at the diagonal goal ``(2, 2)``;
every reward is minus the distance to the task's goal after the move (0 at the
goal). No training policy passes the diagonal goal, so GPI can reach it only through
its one-step improvement, and only where the values of the training policies are
not dominated by where each policy ends:

* closed form (exact SFs of the four greedy policies, the new reward row exact):
  with ``gamma = 0.99`` GPI reaches the new goal from no start, whether the
  recursion stops at a training goal (``terminal="stop"``: each policy ends at its
  goal and GPI heads there) or the goal is absorbing (``"absorbing"``: each policy
  ends *parked* at a wrong goal and GPI avoids them all); with ``gamma = 0.5`` and
  ``"absorbing"`` it reaches it from every start, ``"stop"`` from only some;
* learned: ``SecondOrderSFLoss(terminal="absorbing", gamma=0.5)`` on transitions of
  the four training tasks (each greedy policy then reaches its own goal), a new row
  fitted by ``SFRewardLoss``, and ``GPIPolicy`` reaches the new goal from every start.
"""

from __future__ import annotations

import pytest
import torch
from tabular_fit import fit_reward_row, fit_sfs
from tensordict import TensorDict
from torch import nn

from torchrl_sosf.modules import GPIPolicy, SecondOrderReward, SFValueOperator
from torchrl_sosf.objectives import SecondOrderSFLoss

H = 4  # walls at +-H
CELLS = [(x, y) for x in range(-H, H + 1) for y in range(-H, H + 1)]
S, A, P = len(CELLS), 4, 4
GOALS = [(3, 0), (0, 3), (-3, 0), (0, -3), (2, 2)]  # 4 training goals, the new one
MOVES = [(0, 1), (0, -1), (-1, 0), (1, 0)]
NEW = len(GOALS) - 1


def _lattice():
    index = {c: i for i, c in enumerate(CELLS)}
    nxt = torch.tensor(
        [
            [index[(min(H, max(-H, x + dx)), min(H, max(-H, y + dy)))] for dx, dy in MOVES]
            for x, y in CELLS
        ]
    )
    pos = torch.tensor(CELLS, dtype=torch.float64)
    rewards = torch.stack(
        [-(pos - torch.tensor(g, dtype=torch.float64)).norm(dim=-1) for g in GOALS]
    )
    return nxt, rewards, [index[g] for g in GOALS]


NEXT, REWARDS, GOAL_CELLS = _lattice()
SOURCES = torch.tensor([c for c in range(S) if c not in GOAL_CELLS[:P]])  # not a train goal


def q_of(op, task):
    """The operator's ``action_value`` [S, A] (policy ``task`` on row ``task``)."""
    with torch.no_grad():
        td = TensorDict({"observation": torch.eye(S), "task_id": torch.full((S,), task)}, [S])
        return op(td)["action_value"].double()


def optimal_q(task, gamma):
    """``Q*`` [S, A] of training task ``task`` (its episode ends at its goal)."""
    cont = torch.ones(S, dtype=torch.float64)
    cont[GOAL_CELLS[task]] = 0.0
    v = torch.zeros(S, dtype=torch.float64)
    for _ in range(300):
        q = REWARDS[task][NEXT] + gamma * (cont * v)[NEXT]
        v = q.max(-1).values
    return q


def closed_form_psi(task, policy, gamma, terminal):
    """SFs [S, A, S] (one-hot phi) of ``policy`` in training task ``task``'s episodes."""
    goal = GOAL_CELLS[task]
    eye = torch.eye(S, dtype=torch.float64)
    phi_next = eye[NEXT]  # [S, A, S]: phi(s')
    if terminal == "absorbing":  # a terminal s' repeats forever
        phi_next[:, :, goal] /= 1.0 - gamma
    psi = torch.zeros(S, A, S, dtype=torch.float64)
    for _ in range(400):
        v = psi[torch.arange(S), policy]  # [S, S]: psi(s, pi(s))
        v[goal] = 0.0  # the recursion ends at the goal
        psi = phi_next + gamma * v[NEXT]
    return psi


def tabular_operator(num_tasks, beta=0.0, psi=None):
    encoder = nn.Linear(S, S, bias=False)
    with torch.no_grad():
        encoder.weight.copy_(torch.eye(S))
    encoder.weight.requires_grad_(False)  # known one-hot features
    head = nn.Linear(S, P * A * S, bias=psi is None)
    if psi is not None:  # psi [P, S, A, S] -> the head's columns
        with torch.no_grad():
            head.weight.copy_(psi.permute(0, 2, 3, 1).reshape(P * A * S, S).float())
    return SFValueOperator(
        encoder=encoder,
        psi_head=head,
        lambda_head=None,
        reward=SecondOrderReward(S, num_tasks=num_tasks),
        num_actions=A,
        beta=beta,
        num_policies=P,
    )


def reaches(action, goal):
    """For every start (not a goal): does the policy ``action`` [S] reach ``goal``?"""
    reached = []
    for start in range(S):
        if start in GOAL_CELLS:
            continue
        cell = start
        for _ in range(25):  # Axes' episode length
            cell = int(NEXT[cell, action[cell]])
            if cell == GOAL_CELLS[goal]:
                break
        reached.append(cell == GOAL_CELLS[goal])
    return torch.tensor(reached)


def gpi_reaches(op, row):
    """For every start: does GPI on reward row ``row`` reach the new goal?"""
    with torch.no_grad():
        obs = TensorDict({"observation": torch.eye(S), "task_id": torch.full((S,), row)}, [S])
        action = GPIPolicy(op)(obs)["action"].argmax(-1)
    return reaches(action, NEW)


@pytest.mark.parametrize(
    ("gamma", "terminal", "expected"),
    [
        (0.99, "stop", "none"),
        (0.99, "absorbing", "none"),
        (0.5, "stop", "some"),
        (0.5, "absorbing", "all"),
    ],
)
def test_gpi_reaches_an_unvisited_goal_only_with_a_short_horizon(gamma, terminal, expected):
    psi = torch.stack(
        [closed_form_psi(k, optimal_q(k, gamma).argmax(-1), gamma, terminal) for k in range(P)]
    )
    op = tabular_operator(num_tasks=len(GOALS), psi=psi)
    with torch.no_grad():
        op.reward.o.copy_(REWARDS.float())  # one-hot phi: the exact reward rows
    # the training tasks: policy k on its own row is the optimal Q of task k (both modes)
    for k in range(P):
        own = q_of(op, k)[SOURCES]
        torch.testing.assert_close(own, optimal_q(k, gamma)[SOURCES], atol=1e-3, rtol=1e-4)
    reached = gpi_reaches(op, NEW)
    if expected == "all":
        assert reached.all()
    elif expected == "none":
        assert not reached.any()
    else:
        assert reached.any() and not reached.all()


def test_learned_absorbing_sfs_with_a_short_horizon_reach_the_new_goal():
    torch.manual_seed(0)
    gamma, steps, batch = 0.5, 600, 256
    op = tabular_operator(num_tasks=P)
    loss = SecondOrderSFLoss(op, gamma=gamma, terminal="absorbing")
    terminal = torch.arange(S) == torch.tensor(GOAL_CELLS).unsqueeze(-1)  # [P, S]

    def sample(batch):
        task = torch.randint(P, (batch,))
        s = SOURCES[torch.randint(len(SOURCES), (batch,))]
        a = torch.randint(A, (batch,))
        return task, s, a, NEXT[s, a]

    fit_sfs(loss, sample, REWARDS, terminal, num_actions=A, steps=steps, lr=5e-2, batch=batch)
    # each training policy (greedy on its own row) reaches its goal from every start
    for k in range(P):
        assert reaches(q_of(op, k).argmax(-1), k).all(), k
    # transfer: a new row fitted on the new goal's rewards, everything else frozen
    assert fit_reward_row(op, REWARDS[NEW], steps=400) == P
    assert gpi_reaches(op, P).all()
