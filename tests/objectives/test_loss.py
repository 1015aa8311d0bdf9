"""SecondOrderSFLoss: targets, gradient routing, target networks, keys, beta=0, transfer."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import HardUpdate, SoftUpdate

from torchrl_sosf.modules import make_sf_mlp, packed_outer
from torchrl_sosf.objectives import SecondOrderSFLoss

N_OBS, N_ACT = 5, 3


def batch(n=16, terminated=None, truncated=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    term = torch.zeros(n, 1, dtype=torch.bool) if terminated is None else terminated
    trunc = torch.zeros(n, 1, dtype=torch.bool) if truncated is None else truncated
    return TensorDict(
        {
            "observation": torch.randn(n, N_OBS, generator=g),
            "action": nn.functional.one_hot(torch.randint(N_ACT, (n,), generator=g), N_ACT),
            ("next", "observation"): torch.randn(n, N_OBS, generator=g),
            ("next", "reward"): torch.randn(n, 1, generator=g),
            ("next", "terminated"): term,
            ("next", "truncated"): trunc,
            ("next", "done"): term | trunc,
        },
        [n],
    )


def model(beta=1.0, z=4, seed=0):
    torch.manual_seed(seed)
    return make_sf_mlp(N_OBS, N_ACT, feature_dim=z, beta=beta, z_factor=2)


def manual_targets(op, data, gamma, beta):
    """Reference Bellman targets computed from the operator directly."""
    with torch.no_grad():
        phi_next = op.features(data["next", "observation"])
        psi_next = op.successor_features(phi_next)
        lam_next = op.second_moments(phi_next) if beta else None
        q_next = op.reward.value(psi_next, lam_next, beta)
        best = q_next.argmax(-1)
        idx = torch.arange(len(best))
        cont = (~data["next", "terminated"]).float()
        psi_t = phi_next + gamma * cont * psi_next[idx, best]
        lam_t = packed_outer(phi_next) + gamma * cont * lam_next[idx, best] if beta else None
    return psi_t, lam_t


@pytest.mark.parametrize("beta", [1.0, 0.0])
def test_loss_values_match_manual_computation(beta):
    op = model(beta)
    loss = SecondOrderSFLoss(op, gamma=0.9)
    data = batch(terminated=torch.rand(16, 1, generator=torch.Generator().manual_seed(1)) < 0.3)
    out = loss(data)
    psi_t, lam_t = manual_targets(op, data, 0.9, beta)
    a = data["action"].argmax(-1)
    idx = torch.arange(16)
    phi = op.features(data["observation"])
    psi = op.successor_features(phi)[idx, a]
    torch.testing.assert_close(out["loss_psi"], (psi - psi_t).pow(2).mean())
    phi_next = op.features(data["next", "observation"])
    r = data["next", "reward"].squeeze(-1)
    torch.testing.assert_close(out["loss_reward"], (op.reward(phi_next, beta) - r).pow(2).mean())
    torch.testing.assert_close(
        out["loss_reconstruction"], (op.decoder(phi) - data["observation"]).pow(2).mean()
    )
    if beta:
        lam = op.second_moments(phi)[idx, a]
        torch.testing.assert_close(out["loss_lambda"], (lam - lam_t).pow(2).mean())
    else:
        assert "loss_lambda" not in out.keys()


def test_beta_zero_is_linear_successor_features():
    """beta=0 equals a hand-written linear SF (Kulkarni et al.) loss: Q = psi^T w."""
    op = model(beta=0.0)
    loss = SecondOrderSFLoss(op, gamma=0.95)
    data = batch()
    out = loss(data)
    w = op.reward.o
    with torch.no_grad():
        phi_next = op.features(data["next", "observation"])
        psi_next = op.successor_features(phi_next)
        best = (psi_next @ w).argmax(-1)  # greedy on psi^T w only
        target = phi_next + 0.95 * psi_next[torch.arange(16), best]
    phi = op.features(data["observation"])
    psi = op.successor_features(phi)[torch.arange(16), data["action"].argmax(-1)]
    torch.testing.assert_close(out["loss_psi"], (psi - target).pow(2).mean())
    torch.testing.assert_close(
        out["loss_reward"], (phi_next @ w - data["next", "reward"].squeeze(-1)).pow(2).mean()
    )
    # the second-order parameters play no part: changing A changes nothing
    with torch.no_grad():
        op.reward.L.add_(1.0)
    out2 = loss(data)
    for key in ("loss_psi", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], out2[key])
    # a beta=1 loss on the same weights differs (A now matters)
    assert not torch.allclose(
        SecondOrderSFLoss(model(1.0), gamma=0.95)(data)["loss_reward"], out["loss_reward"]
    )


def test_termination_stops_bootstrap_truncation_does_not():
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9)
    n = 6
    term = torch.tensor([[True], [False], [False], [True], [False], [False]])
    trunc = torch.tensor([[False], [True], [False], [False], [True], [False]])
    data = batch(n, terminated=term, truncated=trunc)
    psi_t, lam_t = manual_targets(op, data, 0.9, 1.0)
    phi_next = op.features(data["next", "observation"]).detach()
    # terminated rows: target is the cumulant alone
    torch.testing.assert_close(psi_t[term.squeeze(-1)], phi_next[term.squeeze(-1)])
    torch.testing.assert_close(lam_t[term.squeeze(-1)], packed_outer(phi_next)[term.squeeze(-1)])
    # truncated rows bootstrap
    assert not torch.allclose(psi_t[trunc.squeeze(-1)], phi_next[trunc.squeeze(-1)])
    loss.reduction = "none"
    out = loss(data)
    a = data["action"].argmax(-1)
    psi = op.successor_features(op.features(data["observation"]))[torch.arange(n), a]
    torch.testing.assert_close(out["loss_psi"], (psi - psi_t).pow(2).mean(-1))


def _grads(loss, out_key, data):
    loss.zero_grad(set_to_none=True)
    out = loss(data)
    out[out_key].backward()
    op = loss.value_operator
    parts = {
        "encoder": op.encoder,
        "psi": op.psi_head,
        "lambda": op.lambda_head,
        "decoder": op.decoder,
        "reward": op.reward,
    }
    return {
        name: any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters())
        for name, m in parts.items()
    }


@pytest.mark.parametrize(
    "key, expected",
    [
        ("loss_psi", {"psi"}),
        ("loss_lambda", {"lambda"}),
        ("loss_reward", {"encoder", "reward"}),
        ("loss_reconstruction", {"encoder", "decoder"}),
    ],
)
def test_gradient_routing(key, expected):
    loss = SecondOrderSFLoss(model(), gamma=0.9)
    got = _grads(loss, key, batch())
    assert {k for k, v in got.items() if v} == expected


@pytest.mark.parametrize(
    "key, expected",
    [
        ("loss_psi", {"psi", "encoder"}),
        ("loss_lambda", {"lambda", "encoder"}),
        ("loss_reward", {"encoder", "reward"}),
        ("loss_reconstruction", {"encoder", "decoder"}),
    ],
)
def test_td_trains_encoder_routes_the_td_losses_into_the_encoder(key, expected):
    loss = SecondOrderSFLoss(model(), gamma=0.9, td_trains_encoder=True)
    got = _grads(loss, key, batch())
    assert {k for k, v in got.items() if v} == expected
    # same losses as without the option: only where their gradients go differs
    torch.manual_seed(0)
    data = batch()
    plain = SecondOrderSFLoss(loss.value_operator, gamma=0.9)
    for name in ("loss_psi", "loss_lambda", "loss_reward"):
        torch.testing.assert_close(loss(data)[name], plain(data)[name])
    with pytest.raises(TypeError, match="td_trains_encoder must be a bool"):
        SecondOrderSFLoss(model(), td_trains_encoder="yes")


@pytest.mark.parametrize("td_trains_encoder", [False, True])
@pytest.mark.parametrize("beta", [1.0, 0.0])
def test_loss_q_is_the_td_loss_of_the_implied_value(beta, td_trains_encoder):
    op = model(beta)
    loss = SecondOrderSFLoss(op, gamma=0.9, q_td_weight=0.5, td_trains_encoder=td_trains_encoder)
    data = batch(terminated=torch.rand(16, 1, generator=torch.Generator().manual_seed(2)) < 0.3)
    out = loss(data)
    with torch.no_grad():  # targets: the lagged copies equal the online nets here
        phi_next = op.features(data["next", "observation"])
        lam_next = op.second_moments(phi_next) if beta else None
        q_next = op.reward.value(op.successor_features(phi_next), lam_next, beta).max(-1).values
        cont = (~data["next", "terminated"]).float().squeeze(-1)
        target = data["next", "reward"].squeeze(-1) + 0.9 * cont * q_next
        phi = op.features(data["observation"])
        lam = op.second_moments(phi) if beta else None
        q = op.reward.value(op.successor_features(phi), lam, beta)
        q = q.gather(-1, data["action"].argmax(-1, keepdim=True)).squeeze(-1)
    torch.testing.assert_close(out["loss_q"], 0.5 * (q - target).pow(2).mean())
    # it trains the encoder and the heads; o and A stay the reward's (loss_reward only)
    got = _grads(SecondOrderSFLoss(model(), gamma=0.9, q_td_weight=1.0), "loss_q", data)
    assert {k for k, v in got.items() if v} == {"encoder", "psi", "lambda"}
    # the other losses keep their values; with the default weight there is no loss_q
    plain = SecondOrderSFLoss(op, gamma=0.9, td_trains_encoder=td_trains_encoder)
    plain_out = plain(data)
    assert "loss_q" not in plain_out.keys()
    for name in ("loss_psi", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[name], plain_out[name])


@pytest.mark.parametrize(
    "bad, error",
    [(-0.1, ValueError), (float("nan"), ValueError), (True, TypeError), ("1", TypeError)],
)
def test_q_td_weight_rejects_bad_values(bad, error):
    with pytest.raises(error, match="q_td_weight must be a number >= 0"):
        SecondOrderSFLoss(model(), q_td_weight=bad)


def test_double_q_picks_a_star_with_the_online_networks():
    """double_q: a* = argmax of the online Q at s', the targets from the lagged networks."""
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9, double_q=True, q_td_weight=1.0)
    plain = SecondOrderSFLoss(op, gamma=0.9, q_td_weight=1.0)
    data = batch(n=64)
    with torch.no_grad():  # the online networks move away from the lagged copies
        for p in op.psi_head.parameters():
            p.add_(0.5 * torch.randn_like(p))
    out = loss(data)

    def lagged(name, x):
        return loss._target(name)(x)

    with torch.no_grad():
        phi_next_lagged = lagged("encoder_network", data["next", "observation"])
        psi_l = op.reshape_head(lagged("psi_network", phi_next_lagged), "psi_head", (64,))
        lam_l = op.reshape_head(lagged("lambda_network", phi_next_lagged), "lambda_head", (64,))
        phi_next = op.features(data["next", "observation"])
        q_online = op.reward.value(op.successor_features(phi_next), op.second_moments(phi_next))
        best_online = q_online.argmax(-1)
        best_lagged = op.reward.value(psi_l, lam_l).argmax(-1)
        idx = torch.arange(64)
        psi_t = phi_next_lagged + 0.9 * psi_l[idx, best_online]
        psi = op.successor_features(op.features(data["observation"]))[
            idx, data["action"].argmax(-1)
        ]
    assert (best_online != best_lagged).any()  # the test tells the two rules apart
    torch.testing.assert_close(out["loss_psi"], (psi - psi_t).pow(2).mean())
    # the same targets when _targets computes the online phi(s') itself
    torch.testing.assert_close(loss._targets(loss._read(data)).psi, psi_t)
    assert not torch.allclose(out["loss_psi"], plain(data)["loss_psi"])
    with pytest.raises(TypeError, match="double_q must be a bool"):
        SecondOrderSFLoss(model(), double_q=1)


def test_parameter_groups_are_disjoint_and_complete():
    loss = SecondOrderSFLoss(model(), gamma=0.9)
    groups = loss.parameter_groups()
    feats = {id(p) for p in groups["features"]}
    succ = {id(p) for p in groups["successor"]}
    assert not feats & succ
    assert feats | succ == {id(p) for p in loss.parameters()}
    op = loss.value_operator
    assert {id(p) for p in op.psi_head.parameters()} | {
        id(p) for p in op.lambda_head.parameters()
    } == succ


def _flat(params):
    return torch.cat([v.detach().flatten() for v in params.values(True, True)])


def test_target_parameters_unchanged_by_gradient_step_and_moved_by_updater():
    loss = SecondOrderSFLoss(model(), gamma=0.9)
    updater = SoftUpdate(loss, tau=0.5)
    names = ("encoder", "psi", "lambda")
    targets = {n: _flat(getattr(loss, f"target_{n}_network_params")).clone() for n in names}
    online_before = {n: _flat(getattr(loss, f"{n}_network_params")).clone() for n in names}
    optim = torch.optim.SGD(loss.parameters(), lr=0.1)
    out = loss(batch())
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    optim.step()
    for n in names:
        assert torch.equal(_flat(getattr(loss, f"target_{n}_network_params")), targets[n]), n
        assert not torch.equal(_flat(getattr(loss, f"{n}_network_params")), online_before[n]), n
    updater.step()
    for n in names:
        online = _flat(getattr(loss, f"{n}_network_params"))
        # SoftUpdate(tau): target <- tau * target + (1 - tau) * online
        expected = 0.5 * targets[n] + 0.5 * online
        torch.testing.assert_close(_flat(getattr(loss, f"target_{n}_network_params")), expected)


def test_lagged_targets_are_used():
    """With delay_value the targets come from the lagged copies, not the online nets."""
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9)
    HardUpdate(loss, value_network_update_interval=1000)
    data = batch()
    psi_target_before, _ = manual_targets(op, data, 0.9, 1.0)
    # perturb only the online psi head; the lagged copy keeps the old weights
    with torch.no_grad():
        for p in op.psi_head.parameters():
            p.add_(0.5)
    a = data["action"].argmax(-1)
    psi_now = op.successor_features(op.features(data["observation"]))[torch.arange(16), a]
    delayed = loss(data.clone())["loss_psi"]
    torch.testing.assert_close(delayed, (psi_now - psi_target_before).pow(2).mean())
    psi_target_online, _ = manual_targets(op, data, 0.9, 1.0)
    undelayed = SecondOrderSFLoss(op, gamma=0.9, delay_value=False)(data.clone())["loss_psi"]
    torch.testing.assert_close(undelayed, (psi_now - psi_target_online).pow(2).mean())
    assert not torch.allclose(delayed, undelayed)
    # once the updater copies the online weights, the targets follow
    HardUpdate(loss, value_network_update_interval=1).step()
    torch.testing.assert_close(loss(data.clone())["loss_psi"], undelayed)
    # and a loaded state dict (e.g. resuming) is what the targets use
    state = loss.state_dict()
    fresh = SecondOrderSFLoss(model(seed=5), gamma=0.9)
    fresh.load_state_dict(state)
    torch.testing.assert_close(fresh(data.clone())["loss_psi"], undelayed)


def test_set_keys():
    op = model()
    loss = SecondOrderSFLoss(op, gamma=0.9)
    data = batch()
    expected = loss(data.clone())
    renamed = data.clone()
    renamed.rename_key_(("next", "reward"), ("next", "r"))
    renamed.rename_key_(("next", "terminated"), ("next", "term"))
    renamed.rename_key_("action", "act")
    loss.set_keys(reward="r", terminated="term", action="act", priority="prio")
    assert ("next", "r") in loss.in_keys and "act" in loss.in_keys
    out = loss(renamed)
    for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], expected[key])
    assert "prio" in renamed.keys()
    with pytest.raises(ValueError):
        loss.set_keys(not_a_key="x")


def test_reward_loss_steps_only_o_and_A():
    from torchrl_sosf.objectives import SFRewardLoss

    op = model()
    loss = SFRewardLoss(op, init_value=0.1)
    trainable = {n for n, p in op.named_parameters() if p.requires_grad}
    assert trainable == {"reward.o", "reward.L", "reward.R"}
    for p in op.reward.parameters():
        assert torch.all(p == 0.1)
    assert set(loss.parameter_groups()) == {"reward"}
    before = {n: p.detach().clone() for n, p in op.named_parameters()}
    out = loss(batch())
    assert set(k for k in out.keys() if k.startswith("loss_")) == {"loss_reward"}
    optim = torch.optim.Adam([p for p in loss.parameters() if p.requires_grad], lr=0.1)
    out["loss_reward"].backward()
    optim.step()
    changed = {n for n, p in op.named_parameters() if not torch.equal(p, before[n])}
    assert changed == {"reward.o", "reward.L", "reward.R"}


def test_bad_arguments():
    op = model()
    for gamma in (1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\)"):
            SecondOrderSFLoss(op, gamma=gamma)
    with pytest.raises(ValueError, match="loss_function must be one of"):
        SecondOrderSFLoss(op, loss_function="huber")
    with pytest.raises(ValueError, match="reduction"):
        SecondOrderSFLoss(op, reduction="max")
    with pytest.raises(ValueError, match="lambda_head"):
        SecondOrderSFLoss(model(beta=0.0), beta=1.0)
    with pytest.raises(TypeError, match="SFValueOperator"):
        SecondOrderSFLoss(nn.Linear(2, 2))


def test_diagnostics_switch():
    loss = SecondOrderSFLoss(model(), gamma=0.9)
    data = batch()
    full = loss(data)
    assert {"td_error_psi", "lambda_trace", "psi_norm"} <= set(full.keys())
    loss.diagnostics = False
    data = batch()
    lean = loss(data)
    assert set(lean.keys()) == {"loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"}
    assert data["td_error"].shape == (16, 1)  # the priority is still written
    for key in lean.keys():
        torch.testing.assert_close(lean[key], full[key])


@pytest.mark.parametrize("trailing_dim", [False, True])
def test_categorical_actions_give_the_one_hot_losses(trailing_dim):
    one_hot_op = model()
    categorical_op = make_sf_mlp(
        N_OBS, N_ACT, feature_dim=4, beta=1.0, z_factor=2, action_space="categorical"
    )
    categorical_op.load_state_dict(one_hot_op.state_dict())
    data = batch()
    expected = SecondOrderSFLoss(one_hot_op, gamma=0.9)(data.clone())
    index = data["action"].argmax(-1)
    data["action"] = index.unsqueeze(-1) if trailing_dim else index
    out = SecondOrderSFLoss(categorical_op, gamma=0.9)(data)
    for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], expected[key])


# ------------------------------------------------------------ SFRewardLoss
def test_reward_loss_reinitialises_freezes_and_regresses_the_reward():
    from torchrl_sosf.objectives import SFRewardLoss

    op = model()
    loss = SFRewardLoss(op, init_value=0.1)
    assert {n for n, p in op.named_parameters() if p.requires_grad} == {
        "reward.o",
        "reward.L",
        "reward.R",
    }
    assert all(torch.all(p == 0.1) for p in op.reward.parameters())
    assert set(loss.parameter_groups()) == {"reward"}
    assert {id(p) for p in loss.parameters()} == {id(p) for p in op.reward.parameters()}
    data = batch()
    out = loss(data)
    assert set(out.keys()) == {"loss_reward", "reward_error"}
    # closed form: Eq. 8 on the (frozen) features of s'
    with torch.no_grad():
        phi_next = op.features(data["next", "observation"])
    pred = phi_next @ op.reward.o + ((phi_next @ op.reward.matrix()) * phi_next).sum(-1)
    expected = (data["next", "reward"].squeeze(-1) - pred).pow(2).mean()
    torch.testing.assert_close(out["loss_reward"], expected)
    assert loss.in_keys == [("next", "observation"), ("next", "reward")]
    loss.diagnostics = False
    assert set(loss(data).keys()) == {"loss_reward"}


def test_reward_loss_bad_arguments():
    from torchrl_sosf.objectives import SFRewardLoss

    with pytest.raises(ValueError, match="init_noise must be >= 0"):
        SFRewardLoss(model(), init_noise=-0.1)
    with pytest.raises(ValueError, match="init_value must be a finite number"):
        SFRewardLoss(model(), init_value=float("nan"))
    with pytest.raises(ValueError, match="loss_function must be one of"):
        SFRewardLoss(model(), loss_function="huber")
    with pytest.raises(TypeError, match="SFValueOperator"):
        SFRewardLoss(nn.Linear(2, 2))


@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_importance_weights_use_torchrl_reduction(reduction):
    """Priority weights: TorchRL's _reduce_loss, i.e. sum(w l) / sum(w) for the mean."""
    op = model()
    data = batch()
    per_sample = SecondOrderSFLoss(op, gamma=0.9, reduction="none")(data.clone())["loss_psi"]
    w = torch.rand(16, generator=torch.Generator().manual_seed(2)) + 0.5
    out = SecondOrderSFLoss(op, gamma=0.9, reduction=reduction)(
        data.clone().set("priority_weight", w)
    )["loss_psi"]
    expected = {
        "mean": (w * per_sample).sum() / w.sum(),
        "sum": (w * per_sample).sum(),
        "none": w * per_sample,
    }[reduction]
    torch.testing.assert_close(out, expected)


def test_forward_reads_only_the_observation_keys_with_an_action_mask():
    """A mask key on the operator is a policy input, not an encoder input."""
    op = model()
    expected = SecondOrderSFLoss(op, gamma=0.9)(batch())
    op.set_keys(action_mask="mask")
    loss = SecondOrderSFLoss(op, gamma=0.9)
    assert "mask" not in loss.in_keys
    out = loss(batch())
    for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], expected[key])


def with_n_step(data, k, gamma, seed=1):
    """``data`` with n-step entries: s_{t+k} random, returns of k random rewards."""
    g = torch.Generator().manual_seed(seed)
    n = data.shape[0]
    out = data.clone()
    out["n_step", "observation"] = torch.randn(n, N_OBS, generator=g)
    out["n_step", "reward"] = torch.randn(n, 1, generator=g)
    out["n_step", "terminated"] = torch.rand(n, 1, generator=g) < 0.25
    out["n_step", "steps"] = torch.randint(1, k + 1, (n, 1), generator=g)
    return out


@pytest.mark.parametrize("double_q", [False, True])
def test_q_n_step_target_is_the_n_step_return(double_q):
    """q_n_step: loss_q = (R_k + gamma^k (1 - term_k) Q^-(s_{t+k}, a*) - Q(s, a))^2; the
    psi / Lambda losses keep their one-step targets."""
    op = model()
    gamma = 0.9
    loss = SecondOrderSFLoss(op, gamma=gamma, q_td_weight=1.0, q_n_step=True, double_q=double_q)
    one_step = SecondOrderSFLoss(op, gamma=gamma, q_td_weight=1.0, double_q=double_q)
    with torch.no_grad():  # online != lagged, so double_q picks its own a*
        for p in op.psi_head.parameters():
            p.add_(0.5 * torch.randn_like(p))
    data = with_n_step(batch(n=64), k=5, gamma=gamma)
    out = loss(data.clone())
    with torch.no_grad():
        s_k = data["n_step", "observation"]
        phi_l = loss._target("encoder_network")(s_k)
        psi_l = op.reshape_head(loss._target("psi_network")(phi_l), "psi_head", (64,))
        lam_l = op.reshape_head(loss._target("lambda_network")(phi_l), "lambda_head", (64,))
        q_l = op.reward.value(psi_l, lam_l)
        if double_q:
            phi = op.features(s_k)
            best = op.reward.value(op.successor_features(phi), op.second_moments(phi)).argmax(-1)
        else:
            best = q_l.argmax(-1)
        cont = (~data["n_step", "terminated"]).float().squeeze(-1)
        steps = data["n_step", "steps"].squeeze(-1).float()
        target = (
            data["n_step", "reward"].squeeze(-1) + gamma**steps * cont * q_l[torch.arange(64), best]
        )
        feats = op.features(data["observation"])
        taken = data["action"].argmax(-1)
        q = op.reward.value(op.successor_features(feats), op.second_moments(feats))
        q = q[torch.arange(64), taken]
    torch.testing.assert_close(out["loss_q"], (q - target).pow(2).mean())
    # the priority is the n-step TD error too
    written = loss(data)  # writes td_error into data
    torch.testing.assert_close(written["loss_q"], out["loss_q"])
    torch.testing.assert_close(data["td_error"].squeeze(-1), (q - target).pow(2))
    ref = one_step(data.clone())
    for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"):
        torch.testing.assert_close(out[key], ref[key])
    assert not torch.allclose(out["loss_q"], ref["loss_q"])


def test_q_n_step_with_one_step_entries_is_the_one_step_loss():
    """Entries that hold the one-step transition (k = 1) give the one-step loss_q."""
    op = model()
    data = batch(
        n=32, terminated=torch.rand(32, 1, generator=torch.Generator().manual_seed(3)) < 0.3
    )
    data["n_step", "observation"] = data["next", "observation"]
    data["n_step", "reward"] = data["next", "reward"]
    data["n_step", "terminated"] = data["next", "terminated"]
    data["n_step", "steps"] = torch.ones(32, 1, dtype=torch.long)
    n_step = SecondOrderSFLoss(op, gamma=0.8, q_td_weight=2.0, q_n_step=True)(data.clone())
    one = SecondOrderSFLoss(op, gamma=0.8, q_td_weight=2.0)(data.clone())
    torch.testing.assert_close(n_step["loss_q"], one["loss_q"])


def test_q_n_step_errors_name_what_is_missing():
    with pytest.raises(ValueError, match="q_n_step=True needs q_td_weight > 0"):
        SecondOrderSFLoss(model(), q_n_step=True)
    with pytest.raises(ValueError, match="q_n_step=True needs terminal='stop'"):
        SecondOrderSFLoss(model(), q_td_weight=1.0, q_n_step=True, terminal="absorbing")
    with pytest.raises(TypeError, match="q_n_step must be a bool"):
        SecondOrderSFLoss(model(), q_td_weight=1.0, q_n_step=1)
    loss = SecondOrderSFLoss(model(), q_td_weight=1.0, q_n_step=True)
    assert ("n_step", "steps") in loss.in_keys and ("n_step", "observation") in loss.in_keys
    with pytest.raises(KeyError, match=r"no \('n_step', 'observation'\); add .*NStepReturns"):
        loss(batch())
    loss.set_keys(n_step="multi")  # entries elsewhere
    data = with_n_step(batch(), k=3, gamma=0.99)
    data.rename_key_("n_step", "multi")
    assert "loss_q" in loss(data).keys()
