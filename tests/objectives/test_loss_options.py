"""SecondOrderSFLoss options beyond the paper: n-step SF targets, a lagged reward model,
reward scale and loss weights, checked against closed forms."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from test_loss import batch as loss_batch  # noqa: E402 - the shared random batch and model
from test_loss import model
from torch import nn
from torchrl.objectives import HardUpdate

from torchrl_sosf.data import NStepReturns
from torchrl_sosf.modules import (
    SecondOrderReward,
    SFValueOperator,
    pack_symmetric,
    packed_size,
)
from torchrl_sosf.objectives import SecondOrderSFLoss

# a deterministic chain 0 -> 1 -> ... -> TERMINAL, one-hot features, two actions that
# both move right: psi(s, a) = sum_{j >= 0} gamma^j e_{s+j+1} up to the terminal state
CHAIN, GAMMA = 6, 0.8
TERMINAL = CHAIN - 1


def chain_psi(s: int) -> torch.Tensor:
    """The exact psi of state ``s`` (cumulant phi(s'), the terminal's features included)."""
    psi = torch.zeros(CHAIN)
    for j, s_next in enumerate(range(s + 1, CHAIN)):
        psi[s_next] = GAMMA**j
    return psi


def chain_operator(exact_heads: bool) -> SFValueOperator:
    """A tabular operator on the chain: identity encoder, linear heads that hold the
    exact psi / Lambda (``exact_heads``) or zero."""
    z, n_act = CHAIN, 2
    encoder = nn.Linear(CHAIN, z, bias=False)
    psi_head = nn.Linear(z, n_act * z, bias=False)
    lambda_head = nn.Linear(z, n_act * packed_size(z), bias=False)
    with torch.no_grad():
        encoder.weight.copy_(torch.eye(z))
        psi_head.weight.zero_()
        lambda_head.weight.zero_()
        if exact_heads:  # one-hot phi: column s of the weights is the value at s
            for s in range(CHAIN - 1):
                psi = chain_psi(s)
                lam = pack_symmetric(torch.diag(psi))  # one-hot features: diagonal
                for a in range(n_act):
                    psi_head.weight[a * z : (a + 1) * z, s] = psi
                    lambda_head.weight[a * lam.numel() : (a + 1) * lam.numel(), s] = lam
    return SFValueOperator(
        encoder=encoder,
        psi_head=psi_head,
        lambda_head=lambda_head,
        reward=SecondOrderReward(z),
        num_actions=n_act,
        beta=1.0,
    )


def chain_rollout() -> TensorDict:
    """Two full episodes 0..TERMINAL, then two steps cut by the end of the batch: [1, T]."""
    states = list(range(CHAIN - 1)) * 2 + [0, 1]
    eye = torch.eye(CHAIN)
    s = torch.tensor(states)
    term = (s + 1 == TERMINAL).reshape(1, -1, 1)
    return TensorDict(
        {
            "observation": eye[s].unsqueeze(0),
            "action": nn.functional.one_hot(s % 2, 2).unsqueeze(0),
            ("next", "observation"): eye[s + 1].unsqueeze(0),
            ("next", "reward"): torch.randn(1, len(states), 1),
            ("next", "terminated"): term,
            ("next", "done"): term,
        },
        [1, len(states)],
    )


def n_step_targets(op, n: int):
    loss = SecondOrderSFLoss(op, gamma=GAMMA, sf_n_step=True)
    data = NStepReturns(n, GAMMA, path=True)(chain_rollout()).reshape(-1)
    batch = loss._read(data)
    return loss._targets(batch), data


@pytest.mark.parametrize("n", [1, 3, 5])
def test_n_step_targets_of_the_exact_sfs_are_the_exact_sfs(n):
    """The exact psi / Lambda are the fixed point of the n-step targets, for every window:
    full ones, ones cut by the episode's end and ones cut by the end of the batch."""
    targets, data = n_step_targets(chain_operator(exact_heads=True), n)
    states = data["observation"].argmax(-1).tolist()
    expected = torch.stack([chain_psi(s) for s in states])
    torch.testing.assert_close(targets.psi, expected)
    expected_lambda = torch.stack([pack_symmetric(torch.diag(chain_psi(s))) for s in states])
    torch.testing.assert_close(targets.lambda_, expected_lambda)


def test_n_step_targets_sum_the_cumulants_of_the_window():
    """With heads at zero the bootstrap vanishes: the target is sum_{j<k} gamma^j
    phi(s_{t+j+1}), k = 3 or up to the episode's end or the batch's end."""
    n = 3
    targets, data = n_step_targets(chain_operator(exact_heads=False), n)
    states = data["observation"].argmax(-1).tolist()
    expected = []  # the batch: episodes at steps 0..4 and 5..9, then steps 10, 11
    for t, s in enumerate(states):
        episode_end = 4 if t < 5 else 9 if t < 10 else len(states) - 1
        k = min(n, episode_end - t + 1)
        psi = torch.zeros(CHAIN)
        for j in range(k):
            psi[s + j + 1] += GAMMA**j
        expected.append(psi)
    torch.testing.assert_close(targets.psi, torch.stack(expected))
    # and the one-step target is the next state's features alone: the two differ
    one_step = SecondOrderSFLoss(chain_operator(exact_heads=False), gamma=GAMMA)
    one = one_step._targets(one_step._read(data)).psi
    torch.testing.assert_close(one, data["next", "observation"])
    assert not torch.allclose(one, targets.psi)


def test_n_step_psi_learns_the_closed_form_of_the_chain():
    """Trained from zero heads by the n-step TD loss alone, psi reaches the closed form."""
    torch.manual_seed(0)
    op = chain_operator(exact_heads=False)
    loss = SecondOrderSFLoss(op, gamma=GAMMA, sf_n_step=True)
    updater = HardUpdate(loss, value_network_update_interval=10)
    optim = torch.optim.Adam(op.psi_head.parameters(), lr=0.05)
    data = NStepReturns(3, GAMMA, path=True)(chain_rollout()).reshape(-1)
    for _ in range(300):
        out = loss(data.clone())
        optim.zero_grad()
        out["loss_psi"].backward()
        optim.step()
        updater.step()
    with torch.no_grad():
        psi = op.successor_features(op.features(torch.eye(CHAIN)[: CHAIN - 1]))
    # the rollout takes action s % 2 in state s: only those entries are trained
    expected = torch.stack([chain_psi(s) for s in range(CHAIN - 1)])
    taken = torch.arange(CHAIN - 1) % 2
    learned = psi[torch.arange(CHAIN - 1), taken]
    torch.testing.assert_close(learned, expected, atol=2e-3, rtol=0)


def test_n_step_options_name_what_is_wrong():
    op = chain_operator(exact_heads=False)
    with pytest.raises(ValueError, match="sf_n_step=True needs terminal='stop'"):
        SecondOrderSFLoss(op, sf_n_step=True, terminal="absorbing")
    with pytest.raises(TypeError, match="sf_n_step must be a bool"):
        SecondOrderSFLoss(op, sf_n_step=1)
    loss = SecondOrderSFLoss(op, sf_n_step=True)
    assert ("n_step", "path", "observation") in loss.in_keys
    data = NStepReturns(3, GAMMA)(chain_rollout()).reshape(-1)  # no path
    with pytest.raises(KeyError, match=r"sf_n_step=True.*NStepReturns\(n_steps, gamma=.*path=True"):
        loss(data)


# -- a lagged reward model ---------------------------------------------------------------
def batch(n=32, seed=0):
    """test_loss.py's batch, with a fifth of the transitions terminal."""
    term = torch.rand(n, 1, generator=torch.Generator().manual_seed(seed + 1)) < 0.2
    return loss_batch(n, terminated=term, seed=seed)


def test_lagged_reward_freezes_the_target_q_until_the_update():
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9, lagged_reward=True, q_td_weight=1.0)
    updater = HardUpdate(loss, value_network_update_interval=1)
    data = batch()
    before = loss._targets(loss._read(data))
    with torch.no_grad():  # the online reward model moves
        for p in op.reward.parameters():
            p.add_(torch.randn_like(p))
    frozen = loss._targets(loss._read(data))
    torch.testing.assert_close(frozen.q, before.q)
    torch.testing.assert_close(frozen.psi, before.psi)
    # without the lagged copy, the same move changes the target at once
    online = SecondOrderSFLoss(op, gamma=0.9, q_td_weight=1.0)
    assert not torch.allclose(online._targets(online._read(data)).q, before.q)
    # the updater copies the online reward into the lagged one (HardUpdate copies once
    # its counter reaches the interval: at the second call for interval 1)
    updater.step()
    updater.step()
    synced = loss._targets(loss._read(data))
    torch.testing.assert_close(synced.q, online._targets(online._read(data)).q)
    for key, value in loss.target_reward_network_params.items(True, True):
        torch.testing.assert_close(value, loss.reward_network_params.get(key).data)
    # the copy is part of the loss's state (checkpoints) and not trained
    assert any(k.startswith("target_reward_network_params") for k in loss.state_dict())
    assert not any(p.requires_grad for p in loss.target_reward_network_params.values(True, True))


def test_without_lagged_reward_the_state_has_no_copy():
    loss = SecondOrderSFLoss(model())
    assert not any("reward_network" in k for k in loss.state_dict())


# -- reward scale and loss weights ---------------------------------------------------------
def test_reward_scale_is_the_loss_of_the_scaled_reward():
    op = model()
    data = batch()
    scaled = data.clone()
    scaled["next", "reward"] = scaled["next", "reward"] * 0.1
    out = SecondOrderSFLoss(op, reward_scale=0.1, q_td_weight=1.0)(data.clone())
    ref = SecondOrderSFLoss(op, q_td_weight=1.0)(scaled)
    for key in ("loss_reward", "loss_q", "loss_psi", "loss_lambda"):
        torch.testing.assert_close(out[key], ref[key])


def test_loss_weights_scale_their_losses_only():
    op = model()
    data = batch()
    ref = SecondOrderSFLoss(op)(data.clone())
    out = SecondOrderSFLoss(op, reconstruction_weight=0.25, reward_weight=3.0)(data.clone())
    torch.testing.assert_close(out["loss_reconstruction"], 0.25 * ref["loss_reconstruction"])
    torch.testing.assert_close(out["loss_reward"], 3.0 * ref["loss_reward"])
    torch.testing.assert_close(out["loss_psi"], ref["loss_psi"])
    zero = SecondOrderSFLoss(op, reconstruction_weight=0.0)(data.clone())
    assert zero["loss_reconstruction"].item() == 0.0


def test_sf_td_weight_scales_the_psi_and_lambda_losses_only():
    op = model()
    data = batch()
    ref = SecondOrderSFLoss(op, q_td_weight=1.0)(data.clone())
    out = SecondOrderSFLoss(op, q_td_weight=1.0, sf_td_weight=0.25)(data.clone())
    for key in ("loss_psi", "loss_lambda"):
        torch.testing.assert_close(out[key], 0.25 * ref[key])
    for key in ("loss_q", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], ref[key])


def test_sf_td_weight_zero_leaves_the_heads_to_loss_q():
    """At 0 the heads' gradient is loss_q's alone (the factored-DQN control)."""
    data = batch()

    def head_grads(sf_td_weight: float, keys: tuple[str, ...]) -> list[torch.Tensor]:
        op = model()  # seeded: the same initial weights each call
        loss = SecondOrderSFLoss(op, q_td_weight=1.0, sf_td_weight=sf_td_weight)
        out = loss(data.clone())
        sum(out[k] for k in keys).backward()
        return [p.grad.clone() for p in (*op.psi_head.parameters(), *op.lambda_head.parameters())]

    control = head_grads(0.0, ("loss_psi", "loss_lambda", "loss_q"))
    q_only = head_grads(1.0, ("loss_q",))
    for got, want in zip(control, q_only, strict=True):
        torch.testing.assert_close(got, want)
    assert any(g.abs().sum() > 0 for g in control)


# -- a frozen encoder (transfer.mode=sf) ------------------------------------------------
def test_a_frozen_encoder_leaves_the_features_and_their_losses_alone():
    """freeze_encoder: the TD and reward losses equal the unfrozen loss's (same forward),
    only the heads and o, L, R get gradients, and the reconstruction loss is left out."""
    data = batch()
    ref = SecondOrderSFLoss(model(), gamma=0.9, q_td_weight=1.0)(data.clone())
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9, q_td_weight=1.0, freeze_encoder=True)
    out = loss(data.clone())
    assert "loss_reconstruction" not in out.keys()
    for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_q"):
        torch.testing.assert_close(out[key], ref[key])
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    for module, learns in [
        (op.encoder, False),
        (op.decoder, False),
        (op.psi_head, True),
        (op.lambda_head, True),
        (op.reward, True),
    ]:
        grads = [p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters()]
        assert grads and all(grads) == learns and any(grads) == learns, module
    groups = loss.parameter_groups()
    assert {id(p) for p in groups["features"]} == {id(p) for p in op.reward.parameters()}
    with pytest.raises(ValueError, match="freeze_encoder=True and td_trains_encoder=True"):
        SecondOrderSFLoss(model(), freeze_encoder=True, td_trains_encoder=True)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"freeze_encoder": 1}, "freeze_encoder must be a bool"),
        ({"reward_scale": 0.0}, "reward_scale must be a finite number > 0, got 0"),
        ({"reward_scale": -1.0}, "reward_scale must be a finite number >= 0"),
        ({"reconstruction_weight": -0.5}, "reconstruction_weight must be a finite number >= 0"),
        ({"reward_weight": float("nan")}, "reward_weight must be a finite number >= 0"),
        ({"lagged_reward": "yes"}, "lagged_reward must be a bool"),
        ({"sf_td_weight": -1.0}, "sf_td_weight must be a finite number >= 0"),
        ({"sf_td_weight": 0.0}, "sf_td_weight=0 needs q_td_weight > 0"),
    ],
)
def test_bad_options_name_the_argument(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        SecondOrderSFLoss(model(), **kwargs)
