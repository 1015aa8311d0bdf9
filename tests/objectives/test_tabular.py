"""Tabular exactness: the loss learns the closed-form psi, Lambda and Q of a small MDP.

A random MDP with state-based rewards ``R(s')`` and a terminal state. With an
identity (or fixed invertible) encoder and linear heads the model is tabular, so
after training:

* ``Q = psi^T o + tr(A Lambda)`` equals value iteration's ``Q*``;
* ``psi`` and ``Lambda`` equal the closed forms ``(I - gamma P_pi)^{-1} P Phi`` and
  ``(I - gamma P_pi)^{-1} P (Phi Phi^T)`` for the learned greedy policy;
* with one-hot features ``diag(Lambda) = psi`` and the off-diagonals vanish.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import SoftUpdate

from torchrl_sosf.modules import (
    SecondOrderReward,
    SFValueOperator,
    packed_size,
    unpack_symmetric,
)
from torchrl_sosf.objectives import SecondOrderSFLoss

N_STATES, N_ACTIONS, TERMINAL, GAMMA = 5, 3, 4, 0.8


def make_mdp(seed: int = 0):
    torch.manual_seed(seed)
    P = torch.distributions.Dirichlet(torch.full((N_STATES,), 0.6)).sample((N_STATES, N_ACTIONS))
    # make transitions sharper so that the optimal actions are well separated
    P = P.pow(2)
    P = P / P.sum(-1, keepdim=True)
    rewards = torch.rand(N_STATES) * 2 - 1
    rewards[TERMINAL] = 1.0
    return P.double(), rewards.double()


def value_iteration(P, rewards, iters: int = 2000):
    cont = torch.ones(N_STATES, dtype=torch.float64)
    cont[TERMINAL] = 0.0
    q = torch.zeros(N_STATES, N_ACTIONS, dtype=torch.float64)
    for _ in range(iters):
        v = q.max(-1).values
        q = P @ (rewards + GAMMA * cont * v)
    return q


def closed_form(P, features, policy):
    """psi and full Lambda of ``policy`` for features ``phi(s) = features[s]``."""
    S, A = N_STATES, N_ACTIONS
    cont = torch.ones(S, dtype=torch.float64)
    cont[TERMINAL] = 0.0
    # M[(s,a), (s',a')] = P(s'|s,a) (1 - term(s')) [a' = pi(s')]
    M = torch.zeros(S * A, S * A, dtype=torch.float64)
    for s in range(S):
        for a in range(A):
            for s2 in range(S):
                M[s * A + a, s2 * A + policy[s2]] += P[s, a, s2] * cont[s2]
    inv = torch.linalg.inv(torch.eye(S * A, dtype=torch.float64) - GAMMA * M)
    P_flat = P.reshape(S * A, S)
    psi = inv @ (P_flat @ features)
    outer = torch.einsum("si,sj->sij", features, features).reshape(S, -1)
    lam = (inv @ (P_flat @ outer)).reshape(S, A, features.shape[1], features.shape[1])
    return psi.reshape(S, A, -1), lam


def fit(features: torch.Tensor, P, rewards, *, steps: int = 3000, seed: int = 0):
    torch.manual_seed(seed)
    z = features.shape[1]
    encoder = nn.Linear(N_STATES, z, bias=False)
    with torch.no_grad():
        encoder.weight.copy_(features.T.float())
    encoder.weight.requires_grad_(False)  # fixed, known features
    op = SFValueOperator(
        encoder=encoder,
        psi_head=nn.Linear(z, N_ACTIONS * z),
        lambda_head=nn.Linear(z, N_ACTIONS * packed_size(z)),
        reward=SecondOrderReward(z),
        num_actions=N_ACTIONS,
        beta=1.0,
    )
    loss = SecondOrderSFLoss(op, gamma=GAMMA)
    updater = SoftUpdate(loss, tau=0.05)
    params = [p for p in loss.parameters() if p.requires_grad]
    optim = torch.optim.Adam(params, lr=1e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, steps, eta_min=1e-4)
    eye = torch.eye(N_STATES)
    batch = 512
    non_terminal = torch.tensor([s for s in range(N_STATES) if s != TERMINAL])
    for _ in range(steps):
        s = non_terminal[torch.randint(len(non_terminal), (batch,))]
        a = torch.randint(N_ACTIONS, (batch,))
        s2 = torch.multinomial(P[s, a].float(), 1).squeeze(-1)
        term = (s2 == TERMINAL).unsqueeze(-1)
        data = TensorDict(
            {
                "observation": eye[s],
                "action": nn.functional.one_hot(a, N_ACTIONS),
                ("next", "observation"): eye[s2],
                ("next", "reward"): rewards[s2].float().unsqueeze(-1),
                ("next", "terminated"): term,
                ("next", "done"): term,
            },
            [batch],
        )
        out = loss(data)
        total = out["loss_psi"] + out["loss_lambda"] + out["loss_reward"]
        optim.zero_grad()
        total.backward()
        optim.step()
        sched.step()
        updater.step()
    with torch.no_grad():
        td = op(TensorDict({"observation": eye}, [N_STATES]))
    return op, td


@pytest.fixture(scope="module")
def mdp():
    return make_mdp(0)


@pytest.mark.parametrize("kind", ["one_hot", "dense"])
def test_tabular_psi_lambda_q_match_closed_form(mdp, kind):
    P, rewards = mdp
    if kind == "one_hot":
        features = torch.eye(N_STATES, dtype=torch.float64)
    else:
        g = torch.Generator().manual_seed(3)
        features = (
            torch.rand(N_STATES, N_STATES, generator=g) + 0.5 * torch.eye(N_STATES)
        ).double()
    op, td = fit(features, P, rewards)
    nt = [s for s in range(N_STATES) if s != TERMINAL]

    q_star = value_iteration(P, rewards)
    q = td["action_value"].double()
    # the greedy policy is the optimal one and the values match value iteration
    assert torch.equal(q[nt].argmax(-1), q_star[nt].argmax(-1))
    torch.testing.assert_close(q[nt], q_star[nt], atol=0.03, rtol=0.0)

    policy = q.argmax(-1).tolist()
    psi_cf, lam_cf = closed_form(P, features, policy)
    torch.testing.assert_close(td["psi"].double()[nt], psi_cf[nt], atol=0.06, rtol=0.0)
    lam = unpack_symmetric(td["lambda"]).double()
    torch.testing.assert_close(lam[nt], lam_cf[nt], atol=0.06, rtol=0.0)

    if kind == "one_hot":
        # phi phi^T = diag(phi): Lambda is diagonal and its diagonal is psi
        diag = lam.diagonal(dim1=-2, dim2=-1)
        torch.testing.assert_close(diag[nt], td["psi"].double()[nt], atol=0.04, rtol=0.0)
        off = lam - torch.diag_embed(diag)
        assert off[nt].abs().max() < 0.04


def test_closed_form_is_a_fixed_point(mdp):
    """Sanity check of the reference itself: Q from the closed form equals Q*."""
    P, rewards = mdp
    features = torch.eye(N_STATES, dtype=torch.float64)
    q_star = value_iteration(P, rewards)
    psi, _ = closed_form(P, features, q_star.argmax(-1).tolist())
    torch.testing.assert_close(psi @ rewards, q_star)
