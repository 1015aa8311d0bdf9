"""Multi-task successor features and GPI on tabular MDPs, against closed forms.

One-hot features (a frozen identity encoder) and linear heads make the model
tabular. Two training tasks share the dynamics and differ in their rewards ``R_k(s')``:

* each learned ``Q_k`` (policy ``k`` under reward row ``k``) equals value iteration's
  ``Q*_k`` and each ``psi_k`` the closed form ``(I - gamma P_pi)^{-1} P Phi`` of its
  greedy policy;
* for a new reward, :class:`GPIPolicy`'s ``action_value`` equals ``max_i Q^{pi_i}_new``
  computed by policy evaluation, and the GPI policy's value is ``>=`` every
  ``V^{pi_i}_new`` (Barreto et al.'s theorem);

for ``beta = 1`` and ``beta = 0``. The second part is the termination caveat: on a
chain whose training tasks end at their own goals, ``terminal="stop"`` SFs carry
those terminations into the new task (GPI walks to a training goal), while
``terminal="absorbing"`` learns the closed form of the absorbing (shared,
non-terminating) dynamics and GPI reaches the new goal.
"""

from __future__ import annotations

import pytest
import torch
from tabular_fit import fit_reward_row, fit_sfs
from tensordict import TensorDict
from torch import nn

from torchrl_sosf.modules import GPIPolicy, SecondOrderReward, SFValueOperator, packed_size
from torchrl_sosf.objectives import SecondOrderSFLoss

GAMMA = 0.8


def closed_form_psi(P, policy, cont):
    """Successor features (one-hot phi) of ``policy``: [S, A, S].

    ``cont[s']`` is 0 where reaching ``s'`` ends the episode.
    """
    S, A, _ = P.shape
    M = torch.zeros(S * A, S * A, dtype=torch.float64)
    for s in range(S):
        for a in range(A):
            for s2 in range(S):
                M[s * A + a, s2 * A + policy[s2]] += P[s, a, s2] * cont[s2]
    inv = torch.linalg.inv(torch.eye(S * A, dtype=torch.float64) - GAMMA * M)
    return (inv @ P.reshape(S * A, S)).reshape(S, A, S)


def value_iteration(P, reward, cont, iters: int = 1000):
    q = torch.zeros(P.shape[:2], dtype=torch.float64)
    for _ in range(iters):
        q = P @ (reward + GAMMA * cont * q.max(-1).values)
    return q


def make_operator(S, A, beta, num_tasks):
    encoder = nn.Linear(S, S, bias=False)
    with torch.no_grad():
        encoder.weight.copy_(torch.eye(S))
    encoder.weight.requires_grad_(False)  # known one-hot features
    return SFValueOperator(
        encoder=encoder,
        psi_head=nn.Linear(S, num_tasks * A * S),
        lambda_head=nn.Linear(S, num_tasks * A * packed_size(S)) if beta else None,
        reward=SecondOrderReward(S, num_tasks=num_tasks),
        num_actions=A,
        beta=beta,
        num_policies=num_tasks,
    )


def fit(P, rewards, terminal, sources, *, beta, mode, steps=1500, seed=0):
    """Trains a 2-policy operator on transitions of both tasks (random actions).

    ``rewards[k, s']``, ``terminal[k, s']`` (bool: reaching s' ends task k),
    ``sources[k]``: the states episodes of task k are sampled from.
    """
    torch.manual_seed(seed)
    S, A, _ = P.shape
    K = rewards.shape[0]
    op = make_operator(S, A, beta, K)
    loss = SecondOrderSFLoss(op, gamma=GAMMA, terminal=mode)

    def sample(batch):
        task = torch.randint(K, (batch,))
        pick = torch.randint(sources.shape[1], (batch,))
        s = sources[task, pick]
        a = torch.randint(A, (batch,))
        return task, s, a, torch.multinomial(P[s, a].float(), 1).squeeze(-1)

    fit_sfs(loss, sample, rewards, terminal, num_actions=A, steps=steps, lr=1e-2)
    return op


def evaluate(P, policy, reward, cont):
    """Q^pi [S, A] of a deterministic policy, by policy evaluation."""
    return torch.einsum("sap,p->sa", closed_form_psi(P, policy, cont), reward)


def q_of_task(op, task, S):
    with torch.no_grad():
        td = TensorDict({"observation": torch.eye(S), "task_id": torch.full((S,), task)}, [S])
        return op(td)


# -- shared dynamics: a random MDP with one terminal state -----------------------------
N_STATES, N_ACTIONS, TERMINAL = 5, 3, 4


@pytest.fixture(scope="module")
def random_mdp():
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    P = torch.distributions.Dirichlet(torch.full((N_STATES,), 0.6)).sample((N_STATES, N_ACTIONS))
    P = P.pow(2)
    P = (P / P.sum(-1, keepdim=True)).double()
    rewards = (torch.rand(2, N_STATES, generator=g) * 2 - 1).double()
    reward_new = (torch.rand(N_STATES, generator=g) * 2 - 1).double()
    return P, rewards, reward_new


@pytest.mark.parametrize("beta", [1.0, 0.0])
def test_multitask_q_psi_and_gpi_match_closed_form(random_mdp, beta):
    P, rewards, reward_new = random_mdp
    S = N_STATES
    cont = torch.ones(S, dtype=torch.float64)
    cont[TERMINAL] = 0.0  # the same terminal state for every task: shared dynamics
    terminal = (cont == 0).expand(2, S)
    nt = [s for s in range(S) if s != TERMINAL]
    sources = torch.tensor(nt).expand(2, -1)
    op = fit(P, rewards, terminal, sources, beta=beta, mode="stop")

    policies = []
    for k in range(2):
        td = q_of_task(op, k, S)
        q_star = value_iteration(P, rewards[k], cont)
        q = td["action_value"].double()
        assert torch.equal(q[nt].argmax(-1), q_star[nt].argmax(-1)), f"task {k}"
        torch.testing.assert_close(q[nt], q_star[nt], atol=0.08, rtol=0.0)
        policy = q.argmax(-1).tolist()
        psi_cf = closed_form_psi(P, policy, cont)
        psi_k = td["psi"][:, k].double()  # [S, P, A, z] -> policy k
        torch.testing.assert_close(psi_k[nt], psi_cf[nt], atol=0.1, rtol=0.0)
        policies.append(policy)
    assert policies[0] != policies[1], "the two tasks must have different optimal policies"

    row = fit_reward_row(op, reward_new, steps=600)
    torch.testing.assert_close(
        op.reward(torch.eye(S), beta, task=torch.full((S,), row)).double(),
        reward_new,
        atol=0.01,
        rtol=0.0,
    )
    gpi = GPIPolicy(op)
    with torch.no_grad():
        td = gpi(TensorDict({"observation": torch.eye(S), "task_id": torch.full((S,), row)}, [S]))
    q_eval = torch.stack([evaluate(P, pi, reward_new, cont) for pi in policies])  # [2, S, A]
    torch.testing.assert_close(
        td["action_value"].double()[nt], q_eval.max(0).values[nt], atol=0.1, rtol=0.0
    )
    # the maximising policy, where the two values are well apart
    apart = (q_eval[0] - q_eval[1]).abs() > 0.3
    apart[TERMINAL] = False
    assert torch.equal(td["gpi_index"][apart], q_eval.argmax(0)[apart])

    gpi_policy = td["action"].argmax(-1).tolist()
    v_gpi = evaluate(P, gpi_policy, reward_new, cont).gather(1, torch.tensor(gpi_policy)[:, None])
    for pi, q_pi in zip(policies, q_eval):
        v_pi = q_pi.gather(1, torch.tensor(pi)[:, None])
        assert (v_gpi[nt] >= v_pi[nt] - 1e-6).all(), (v_gpi.squeeze(), v_pi.squeeze())


# -- the termination caveat: each training task ends at its own goal ----------------------
CHAIN, GOALS, NEW_GOAL = 7, (0, 6), 3


def chain_mdp():
    """A deterministic chain: action 0 moves left, action 1 right (walls at the ends)."""
    P = torch.zeros(CHAIN, 2, CHAIN, dtype=torch.float64)
    for s in range(CHAIN):
        P[s, 0, max(s - 1, 0)] = 1.0
        P[s, 1, min(s + 1, CHAIN - 1)] = 1.0
    return P


def goal_reward(goal):
    r = -torch.ones(CHAIN, dtype=torch.float64)
    r[goal] = 0.0
    return r


def walk(policy, start, goal, steps=2 * CHAIN):
    s = start
    for _ in range(steps):
        s = max(s - 1, 0) if policy[s] == 0 else min(s + 1, CHAIN - 1)
        if s == goal:
            return True
    return False


@pytest.fixture(scope="module")
def chain_models():
    P = chain_mdp()
    rewards = torch.stack([goal_reward(g) for g in GOALS])
    terminal = torch.zeros(2, CHAIN, dtype=torch.bool)
    for k, g in enumerate(GOALS):
        terminal[k, g] = True
    # a task's episodes never start at (or pass beyond) its own goal
    sources = torch.tensor([[s for s in range(CHAIN) if s != g] for g in GOALS])
    return P, {
        mode: fit(P, rewards, terminal, sources, beta=1.0, mode=mode)
        for mode in ("stop", "absorbing")
    }


def test_absorbing_termination_closed_form_and_gpi_reaches_new_goal(chain_models):
    P, models = chain_models
    op = models["absorbing"]
    assert SecondOrderSFLoss(op).terminal == "stop"  # the default; absorbing is opted into
    starts = [s for s in range(CHAIN) if s not in (*GOALS, NEW_GOAL)]
    for k, goal in enumerate(GOALS):
        td = q_of_task(op, k, CHAIN)
        # absorbing goal: the own task's Q equals the episodic one (reward 0 at the goal)
        cont = torch.ones(CHAIN, dtype=torch.float64)
        cont[goal] = 0.0
        q_star = value_iteration(P, goal_reward(goal), cont)
        src = [s for s in range(CHAIN) if s != goal]
        torch.testing.assert_close(td["action_value"].double()[src], q_star[src], atol=0.05, rtol=0)
        # psi_k is that of the shared dynamics with goal k absorbing
        P_abs = P.clone()
        P_abs[goal] = 0.0
        P_abs[goal, :, goal] = 1.0
        policy = td["action_value"].argmax(-1).tolist()
        psi_cf = closed_form_psi(P_abs, policy, torch.ones(CHAIN, dtype=torch.float64))
        torch.testing.assert_close(td["psi"][:, k].double()[src], psi_cf[src], atol=0.1, rtol=0)

    for mode, reaches in (("absorbing", True), ("stop", False)):
        op = models[mode]
        row = fit_reward_row(op, goal_reward(NEW_GOAL), steps=600)
        gpi = GPIPolicy(op)
        with torch.no_grad():
            obs = TensorDict(
                {"observation": torch.eye(CHAIN), "task_id": torch.full((CHAIN,), row)}, [CHAIN]
            )
            policy = gpi(obs)["action"].argmax(-1).tolist()
        reached = [walk(policy, s, NEW_GOAL) for s in starts]
        if reaches:
            assert all(reached), (mode, policy)
        else:  # the caveat: next to a training goal, GPI heads for it
            assert not all(reached), (mode, policy)
            assert policy[1] == 0 and policy[CHAIN - 2] == 1, policy


def test_absorbing_targets_on_a_terminal_transition():
    """The loss's target of a terminal transition: phi' / (1 - gamma) (absorbing)."""
    op = make_operator(3, 2, 1.0, 2)
    phi_next = torch.eye(3)[[2, 1]]
    data = TensorDict(
        {
            "observation": torch.eye(3)[[0, 1]],
            "action": torch.tensor([[1, 0], [0, 1]]),
            "task_id": torch.tensor([0, 1]),
            ("next", "observation"): phi_next,
            ("next", "reward"): torch.tensor([[-1.0], [-2.0]]),
            ("next", "terminated"): torch.tensor([[True], [True]]),
            ("next", "done"): torch.tensor([[True], [True]]),
        },
        [2],
    )
    losses = {}
    for mode, scale in (("stop", 1.0), ("absorbing", 1.0 / (1.0 - GAMMA))):
        loss = SecondOrderSFLoss(op, gamma=GAMMA, terminal=mode, delay_value=False)
        targets = loss._targets(loss._read(data))
        torch.testing.assert_close(targets.psi, phi_next * scale)
        torch.testing.assert_close(targets.q, torch.tensor([-1.0, -2.0]) * scale)
        losses[mode] = loss(data)["loss_reward"]
    # the terminal state is occupied forever: its reward error weighs 1 / (1 - gamma)
    torch.testing.assert_close(losses["absorbing"], losses["stop"] / (1.0 - GAMMA))
