"""Packed-symmetric helpers, SecondOrderReward, SFValueOperator and the MLP factory."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule

from torchrl_sosf.modules import (
    SecondOrderReward,
    SFValueOperator,
    count_parameters,
    feature_dim_from_packed,
    make_sf_mlp,
    pack_symmetric,
    packed_diagonal,
    packed_outer,
    packed_size,
    packed_trace,
    packed_trace_weights,
    unpack_symmetric,
)


def _sym(*shape):
    m = torch.randn(*shape)
    return m + m.transpose(-1, -2)


@pytest.mark.parametrize("z", [1, 2, 5, 16])
def test_pack_unpack_roundtrip(z):
    lam = _sym(3, 4, z, z)
    packed = pack_symmetric(lam)
    assert packed.shape == (3, 4, packed_size(z))
    torch.testing.assert_close(unpack_symmetric(packed), lam)
    torch.testing.assert_close(packed_diagonal(packed), lam.diagonal(dim1=-2, dim2=-1))
    assert feature_dim_from_packed(packed_size(z)) == z


def test_packed_order_is_row_major_upper_triangle():
    m = torch.arange(9.0).reshape(3, 3)
    m = torch.triu(m) + torch.triu(m, 1).T
    assert pack_symmetric(m).tolist() == [0, 1, 2, 4, 5, 8]


@pytest.mark.parametrize("z", [1, 3, 8])
def test_packed_outer_matches_dense(z):
    phi = torch.randn(6, z)
    dense = phi.unsqueeze(-1) * phi.unsqueeze(-2)
    torch.testing.assert_close(packed_outer(phi), pack_symmetric(dense))


@pytest.mark.parametrize("z", [1, 4, 9])
def test_packed_trace_identity_matches_dense(z):
    A = torch.randn(z, z)  # not symmetric on purpose
    lam = _sym(5, 3, z, z)
    dense = torch.einsum("ij,...ji->...", A, lam)
    torch.testing.assert_close(packed_trace(A, pack_symmetric(lam)), dense, atol=1e-4, rtol=1e-4)
    w = packed_trace_weights(A)
    rows, cols = torch.triu_indices(z, z)
    expected = torch.where(rows == cols, A[rows, cols], A[rows, cols] + A[cols, rows])
    torch.testing.assert_close(w, expected)


def test_packed_size_rejects_bad_values():
    with pytest.raises(ValueError, match="feature_dim"):
        packed_size(0)
    with pytest.raises(ValueError, match="packed size"):
        feature_dim_from_packed(7)
    with pytest.raises(ValueError, match=r"\[\.\.\., z, z\]"):
        pack_symmetric(torch.zeros(2, 3))


@pytest.mark.parametrize("rank", [None, 1, 3])
def test_second_order_reward_formula(rank):
    z = 5
    reward = SecondOrderReward(z, rank=rank)
    f = z if rank is None else rank
    assert reward.L.shape == (z, f) and reward.R.shape == (z, f) and reward.o.shape == (z,)
    A = reward.matrix()
    torch.testing.assert_close(A, reward.L @ reward.R.T)
    if rank is not None:
        assert torch.linalg.matrix_rank(A) <= rank
    phi = torch.randn(7, z)
    dense = phi @ reward.o + torch.einsum("bi,ij,bj->b", phi, A, phi)
    torch.testing.assert_close(reward(phi), dense, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(reward(phi, beta=0.0), phi @ reward.o)
    torch.testing.assert_close(
        reward(phi, beta=0.5),
        phi @ reward.o + 0.5 * torch.einsum("bi,ij,bj->b", phi, A, phi),
        atol=1e-5,
        rtol=1e-5,
    )


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_second_order_reward_rejects_bad_dims(bad):
    with pytest.raises(ValueError, match="feature_dim"):
        SecondOrderReward(bad)
    with pytest.raises(ValueError, match="rank"):
        SecondOrderReward(4, rank=bad)


def test_reset_constant():
    reward = SecondOrderReward(4, rank=2)
    reward.reset_constant_(0.1)
    for p in (reward.o, reward.L, reward.R):
        assert torch.all(p == 0.1)


def _operator(beta=1.0, z=4, n_actions=3, n_obs=6, **kwargs):
    return SFValueOperator(
        encoder=nn.Linear(n_obs, z),
        psi_head=nn.Linear(z, n_actions * z),
        lambda_head=None if beta == 0 else nn.Linear(z, n_actions * packed_size(z)),
        reward=SecondOrderReward(z),
        num_actions=n_actions,
        beta=beta,
        **kwargs,
    )


def test_operator_outputs_and_q_formula():
    op = _operator()
    td = op(TensorDict({"observation": torch.randn(10, 6)}, [10]))
    assert td["phi"].shape == (10, 4)
    assert td["psi"].shape == (10, 3, 4)
    assert td["lambda"].shape == (10, 3, 10)
    assert td["action_value"].shape == (10, 3)
    assert td["chosen_action_value"].shape == (10, 1)
    A = op.reward.matrix()
    lam = unpack_symmetric(td["lambda"])
    dense_q = td["psi"] @ op.reward.o + torch.einsum("ij,baji->ba", A, lam)
    torch.testing.assert_close(td["action_value"], dense_q, atol=1e-5, rtol=1e-5)
    # one-hot greedy action and its value
    assert td["action"].dtype == torch.long
    assert torch.equal(td["action"].argmax(-1), dense_q.argmax(-1))
    assert torch.all(td["action"].sum(-1) == 1)
    torch.testing.assert_close(td["chosen_action_value"].squeeze(-1), dense_q.max(-1).values)


def test_operator_categorical_action_space():
    op = _operator(action_space="categorical")
    td = op(TensorDict({"observation": torch.randn(5, 6)}, [5]))
    assert td["action"].shape == (5,)
    assert torch.equal(td["action"], td["action_value"].argmax(-1))


def test_beta_zero_never_evaluates_lambda_head():
    class Exploding(nn.Module):
        def forward(self, x):
            raise AssertionError("lambda head evaluated with beta=0")

    z, n_actions = 4, 3
    op = SFValueOperator(
        nn.Linear(6, z),
        nn.Linear(z, n_actions * z),
        Exploding(),
        SecondOrderReward(z),
        n_actions,
        beta=0.0,
    )
    td = op(TensorDict({"observation": torch.randn(5, 6)}, [5]))
    assert "lambda" not in td.keys()
    torch.testing.assert_close(td["action_value"], td["psi"] @ op.reward.o)


def test_heads_see_detached_features():
    op = _operator()
    obs = torch.randn(4, 6)
    td = op(TensorDict({"observation": obs}, [4]))
    td["psi"].sum().backward()
    assert op.encoder.weight.grad is None
    assert op.psi_head.weight.grad is not None


def test_operator_multiple_in_keys_and_head_shapes():
    class TwoInputs(nn.Module):
        def __init__(self):
            super().__init__()
            self.lin = nn.Linear(5, 3)

        def forward(self, a, b):
            return self.lin(torch.cat([a, b], -1))

    class ShapedHead(nn.Module):  # returns [..., A, z] directly
        def __init__(self, z, n):
            super().__init__()
            self.lin, self.z, self.n = nn.Linear(z, n * z), z, n

        def forward(self, phi):
            return self.lin(phi).reshape(*phi.shape[:-1], self.n, self.z)

    op = SFValueOperator(
        TwoInputs(),
        ShapedHead(3, 2),
        nn.Linear(3, 2 * 6),
        SecondOrderReward(3),
        2,
        in_keys=["a", ("nested", "b")],
    )
    td = TensorDict({"a": torch.randn(4, 2), ("nested", "b"): torch.randn(4, 3)}, [4])
    op(td)
    assert td["psi"].shape == (4, 2, 3) and td["lambda"].shape == (4, 2, 6)


def test_operator_bad_inputs():
    with pytest.raises(ValueError, match="lambda_head"):
        SFValueOperator(nn.Linear(6, 4), nn.Linear(4, 12), None, SecondOrderReward(4), 3, beta=1.0)
    with pytest.raises(ValueError, match="num_actions"):
        _operator(n_actions=0)
    with pytest.raises(ValueError, match="action_space"):
        _operator(action_space="binary")
    with pytest.raises(ValueError, match="beta"):
        _operator(beta=-1.0)
    op = _operator()
    with pytest.raises(ValueError, match=r"observations of shape \[\(2, 5\)\]"):
        op(TensorDict({"observation": torch.randn(2, 5)}, [2]))
    bad_head = SFValueOperator(
        nn.Linear(6, 4), nn.Linear(4, 7), nn.Linear(4, 30), SecondOrderReward(4), 3
    )
    with pytest.raises(ValueError, match="psi_head must output"):
        bad_head(TensorDict({"observation": torch.randn(2, 6)}, [2]))
    enc_mismatch = SFValueOperator(
        nn.Linear(6, 5), nn.Linear(5, 12), nn.Linear(5, 30), SecondOrderReward(4), 3
    )
    with pytest.raises(ValueError, match="feature_dim"):
        enc_mismatch(TensorDict({"observation": torch.randn(2, 6)}, [2]))


def test_operator_with_egreedy_module():
    op = _operator()
    policy = TensorDictSequential(op, EGreedyModule(op.action_spec, eps_init=1.0, eps_end=1.0))
    td = TensorDict({"observation": torch.randn(4000, 6)}, [4000])
    with set_exploration_type(ExplorationType.RANDOM):
        out = policy(td.clone())
    greedy = out["action_value"].argmax(-1)
    taken = out["action"].argmax(-1)
    # eps = 1: every action is resampled uniformly, so it matches greedy ~1/3 of the time
    agreement = (greedy == taken).float().mean().item()
    assert 0.28 < agreement < 0.39
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td.clone())
    assert torch.equal(out["action"].argmax(-1), out["action_value"].argmax(-1))


def test_make_sf_mlp_structure_and_counts():
    so = make_sf_mlp(4, 4, feature_dim=8, beta=1.0, z_factor=2)
    lin = make_sf_mlp(4, 4, feature_dim=24, beta=0.0, z_factor=2)
    assert so.lambda_head is not None and lin.lambda_head is None
    assert so.psi_head[0].in_features == 8 and so.psi_head[0].out_features == 16
    assert so.lambda_head[-1].out_features == 4 * 36
    td = so(TensorDict({"observation": torch.randn(3, 4)}, [3]))
    assert td["lambda"].shape == (3, 4, 36)
    # linear model: L and R are not counted (they never act when beta=0)
    total_lin = sum(p.numel() for p in lin.parameters())
    assert count_parameters(lin) == total_lin - 2 * 24 * 24
    assert count_parameters(so) == sum(p.numel() for p in so.parameters())
    with pytest.raises(ValueError, match="feature_dim"):
        make_sf_mlp(4, 4, feature_dim=0)
    with pytest.raises(ValueError, match="encoder_activation"):
        make_sf_mlp(4, 4, feature_dim=8, encoder_activation="gelu")


# ---------------------------------------------------- QValueModule composition
def _tied_operator(**kwargs):
    """An operator whose action values are all exactly 0 (o = 0, A = 0)."""
    op = _operator(**kwargs)
    with torch.no_grad():
        for p in op.reward.parameters():
            p.zero_()
    return op


@pytest.mark.parametrize("action_space", ["one-hot", "categorical"])
def test_operator_picks_exactly_one_action_on_ties(action_space):
    from torchrl.modules import QValueModule

    op = _tied_operator(action_space=action_space)
    td = op(TensorDict({"observation": torch.randn(6, 6)}, [6]))
    assert torch.all(td["action_value"] == 0)  # a genuine tie between the 3 actions
    if action_space == "one-hot":
        # TorchRL's own one-hot is value == max: three ones, which a one-hot spec rejects
        assert QValueModule("one-hot")(td["action_value"])[0].sum(-1).tolist() == [3] * 6
        assert td["action"].sum(-1).tolist() == [1] * 6
        assert td["action"].argmax(-1).tolist() == [0] * 6  # the first maximal action
        assert op.action_spec.is_in(td["action"].bool())  # the spec is bool, the action long
    else:
        assert td["action"].tolist() == [0] * 6
    assert td["chosen_action_value"].shape == (6, 1) and torch.all(td["chosen_action_value"] == 0)


@pytest.mark.parametrize("action_space", ["one-hot", "categorical"])
def test_operator_action_mask(action_space):
    op = _operator(action_space=action_space)
    obs = torch.randn(500, 6)
    free = op(TensorDict({"observation": obs}, [500]))
    masked = _operator(action_space=action_space, action_mask_key="mask")
    masked.load_state_dict(op.state_dict())
    op = masked
    assert op.in_keys == ["observation", "mask"]
    best = free["action_value"].argmax(-1)
    mask = torch.ones(500, 3, dtype=torch.bool)
    mask[torch.arange(500), best] = False  # forbid the unmasked greedy action
    td = op(TensorDict({"observation": obs, "mask": mask}, [500]))
    index = td["action"].argmax(-1) if action_space == "one-hot" else td["action"]
    expected = free["action_value"].masked_fill(~mask, -torch.inf).argmax(-1)
    assert torch.equal(index, expected) and not (index == best).any()
    chosen = free["action_value"].gather(-1, expected.unsqueeze(-1))
    torch.testing.assert_close(td["chosen_action_value"], chosen)
    with pytest.raises(KeyError, match="mask"):  # a mask key with no mask is an error
        op(TensorDict({"observation": obs}, [500]))


def test_operator_set_keys_renames_every_output():
    op = _operator()
    op.set_keys(psi="my_psi", lambda_=("sf", "lambda"), action="act", action_value="q")
    td = op(TensorDict({"observation": torch.randn(4, 6)}, [4]))
    assert {"my_psi", ("sf", "lambda"), "act", "q", "phi", "chosen_action_value"} <= set(
        td.keys(True, True)
    )
    assert "psi" not in td.keys() and "action" not in td.keys()
    assert op.out_keys == ["phi", "my_psi", ("sf", "lambda"), "q", "act", "chosen_action_value"]
    assert op.action_spec is op.spec["act"]
    with pytest.raises(ValueError, match="unknown SF key"):
        op.set_keys(lambda_key="x")


def test_reshape_head_is_public_and_checks_the_head():
    op = _operator()  # z = 4, 3 actions
    flat = torch.randn(2, 5, 3 * 10)
    assert op.reshape_head(flat, "lambda_head", torch.Size([2, 5])).shape == (2, 5, 3, 10)
    shaped = torch.randn(2, 3, 4)
    assert op.reshape_head(shaped, "psi_head", torch.Size([2])) is shaped
    with pytest.raises(ValueError, match="head must be one of"):
        op.reshape_head(flat, "psi", torch.Size([2, 5]))
    with pytest.raises(ValueError, match="psi_head must output"):
        op.reshape_head(flat, "psi_head", torch.Size([2, 5]))


def test_operator_state_dict_keys_unchanged_by_the_qvalue_module():
    """The composed QValueModule holds no state: checkpoints keep their keys."""
    keys = set(_operator().state_dict())
    assert keys == {
        f"{m}.{p}" for m in ("encoder", "psi_head", "lambda_head") for p in ("weight", "bias")
    } | {"reward.o", "reward.L", "reward.R"}
