"""LambdaNoiseExploration / VarianceBonusExploration: contract, closed-form statistics,
collectors (single- and multi-process), and the config wiring."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs.utils import ExplorationType, set_exploration_type

import torchrl_sosf.modules.exploration as exploration_module
from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ConfigError, ReacherEnvConfig, TrainConfig, validate
from torchrl_sosf.modules import (
    LambdaNoiseExploration,
    SecondOrderReward,
    SFValueOperator,
    VarianceBonusExploration,
    make_sf_mlp,
    occupancy_covariance,
    pack_symmetric,
    unpack_symmetric,
)


def _model(seed=0, action_space="one-hot", obs=4, actions=4, z=3):
    torch.manual_seed(seed)
    op = make_sf_mlp(obs, actions, feature_dim=z, action_space=action_space)
    with torch.no_grad():  # a reward model with O(1) entries, so both terms matter
        op.reward.o.normal_()
        op.reward.L.normal_()
        op.reward.R.normal_()
    return op


def _obs(n=256, obs=4, seed=1):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"observation": torch.randn(n, obs, generator=g)}, [n])


class _FixedHeads(nn.Module):
    """Returns constant psi / Lambda outputs, broadcast over the batch."""

    def __init__(self, value: torch.Tensor):
        super().__init__()
        self.register_buffer("value", value)

    def forward(self, phi):
        return self.value.expand(*phi.shape[:-1], *self.value.shape)


def _hand_made(psi, packed_lambda, o, A, beta=1.0):
    """An operator whose psi [A, z] and packed Lambda [A, P] are the given constants."""
    z = psi.shape[-1]
    reward = SecondOrderReward(z, rank=z)
    with torch.no_grad():
        reward.o.copy_(o)
        reward.L.copy_(A)  # A = L R^T with R = I
        reward.R.copy_(torch.eye(z))
    return SFValueOperator(
        encoder=nn.Linear(1, z),
        psi_head=_FixedHeads(psi),
        lambda_head=_FixedHeads(packed_lambda),
        reward=reward,
        num_actions=psi.shape[0],
        beta=beta,
    )


# ------------------------------------------------------------------- contract
@pytest.mark.parametrize("cls", ["noise", "bonus"])
def test_pass_through_under_deterministic(cls):
    op = _model()
    explore = (
        LambdaNoiseExploration(op, alpha_init=5.0)
        if cls == "noise"
        else VarianceBonusExploration(op, gamma=0.9, kappa_init=50.0)
    )
    policy = TensorDictSequential(op, explore)
    td = _obs()
    greedy = op(td.clone())
    for mode in (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN):
        with set_exploration_type(mode):
            out = policy(td.clone())
        assert torch.equal(out["action"], greedy["action"])
        assert torch.equal(out["action_value"], greedy["action_value"])
        assert "reward_std" not in out
    # RANDOM and unset both explore: with this much noise many actions change
    for ctx in (set_exploration_type(ExplorationType.RANDOM), torch.no_grad()):
        with ctx:
            out = policy(td.clone())
        changed = (out["action"] != greedy["action"]).any(-1).float().mean()
        assert changed > 0.05
        # the written action is the argmax of the written action values
        assert torch.equal(out["action"].argmax(-1), out["action_value"].argmax(-1))
        assert torch.equal(out["chosen_action_value"].squeeze(-1), out["action_value"].amax(-1))


def test_alpha_annealing_and_buffers():
    op = _model()
    explore = LambdaNoiseExploration(op, alpha_init=2.0, alpha_end=0.5, annealing_num_steps=300)
    assert {k for k, _ in explore.named_buffers()} == {"alpha", "alpha_init", "alpha_end"}
    # the operator's parameters are not registered a second time
    assert not list(explore.parameters())
    seen = []
    for frames in (100, 50, 50, 99, 1, 500):
        explore.step(frames)
        seen.append(explore.alpha.item())
    expected = [1.5, 1.25, 1.0, 0.505, 0.5, 0.5]
    assert seen == pytest.approx(expected, abs=1e-6)
    assert builders.annealed_values(explore) == {"alpha": pytest.approx(0.5)}
    # state_dict carries alpha (what a checkpoint / weight sync reads)
    fresh = LambdaNoiseExploration(op, alpha_init=2.0, alpha_end=0.5, annealing_num_steps=300)
    fresh.load_state_dict(explore.state_dict())
    assert fresh.alpha.item() == pytest.approx(0.5)
    bonus = VarianceBonusExploration(
        op, gamma=0.9, kappa_init=1.0, kappa_end=0.0, annealing_num_steps=10
    )
    bonus.step(4)
    assert bonus.kappa.item() == pytest.approx(0.6)
    assert builders.annealed_values(bonus) == {"kappa": pytest.approx(0.6)}


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(noise="laplace"), "noise must be one of"),
        (dict(alpha_init=-1.0), "alpha_init"),
        (dict(alpha_init=0.1, alpha_end=0.2), "alpha_end must be <= alpha_init"),
        (dict(alpha_end=float("nan")), "alpha_end"),
        (dict(annealing_num_steps=0), "annealing_num_steps"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LambdaNoiseExploration(_model(), **kwargs)


def test_needs_lambda():
    linear = make_sf_mlp(4, 4, feature_dim=3, beta=0.0)
    with pytest.raises(ValueError, match="beta != 0"):
        LambdaNoiseExploration(linear)
    with pytest.raises(ValueError, match="gamma"):
        VarianceBonusExploration(_model(), gamma=1.0)


@pytest.mark.parametrize("noise", ["uniform", "gaussian", "per_entry"])
@pytest.mark.parametrize("action_space", ["one-hot", "categorical"])
def test_zero_noise_reproduces_greedy(noise, action_space):
    op = _model(action_space=action_space)
    explore = LambdaNoiseExploration(op, noise=noise, alpha_init=0.0, alpha_end=0.0)
    td = _obs()
    greedy = op(td.clone())
    out = explore(op(td.clone()))
    assert torch.equal(out["action"], greedy["action"])
    assert out["action"].dtype == greedy["action"].dtype
    torch.testing.assert_close(out["action_value"], greedy["action_value"])


@pytest.mark.parametrize("noise", ["uniform", "gaussian", "per_entry"])
def test_noisy_values_match_dense_formula(noise):
    """Q_hat = psi^T o + beta tr(A (Lambda + eps * Lambda)), with eps redrawn from the same seed."""
    op = _model(z=4)
    explore = LambdaNoiseExploration(op, noise=noise, alpha_init=0.7)
    td = op(_obs(64))
    torch.manual_seed(5)
    out = explore(td.clone())
    torch.manual_seed(5)
    eps = explore.sample_eps(td["lambda"])
    if noise == "per_entry":
        assert eps.shape == td["lambda"].shape
        assert eps.abs().max() <= 0.7 and eps.std() > 0.2
    else:  # one scalar per sample
        assert eps.shape == (64, 1, 1)
    lam = unpack_symmetric(td["lambda"])
    lam_hat = lam + unpack_symmetric(eps.expand_as(td["lambda"])) * lam
    A = op.reward.matrix()
    dense = td["psi"] @ op.reward.o + op.beta * (A @ lam_hat).diagonal(dim1=-2, dim2=-1).sum(-1)
    torch.testing.assert_close(out["action_value"], dense, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(out["action_value"], td["action_value"])


# ------------------------------------------------- frequency statistics (closed form)
def _flip_frequency(op, explore, n):
    td = TensorDict({"observation": torch.zeros(n, 1)}, [n])
    greedy = op(td.clone())["action"].argmax(-1)
    assert (greedy == 0).all()
    out = explore(op(td))
    return (out["action"].argmax(-1) != greedy).float().mean().item()


def _binomial_tolerance(p, n):
    return 4.5 * math.sqrt(p * (1 - p) / n) + 1e-3


@pytest.mark.parametrize("noise", ["uniform", "gaussian"])
def test_scalar_noise_flip_probability(noise):
    """Two actions, z = 1, o = 1, A = 1: Q_hat(a) = l_a + (1 + eps) q_a.

    l = (1.0, 0.0), q = (0.5, 1.2): greedy picks a = 0 (1.5 > 1.2); a = 1 wins when
    (1 + eps)(q_1 - q_0) > l_0 - l_1, i.e. eps > 1 / 0.7 - 1 = 3/7.
    """
    psi = torch.tensor([[1.0], [0.0]])
    lam = torch.tensor([[0.5], [1.2]])
    op = _hand_made(psi, lam, o=torch.ones(1), A=torch.ones(1, 1))
    alpha, n = 1.0, 40_000
    explore = LambdaNoiseExploration(op, noise=noise, alpha_init=alpha, alpha_end=alpha)
    t = 3.0 / 7.0
    if noise == "uniform":
        expected = (alpha - t) / (2 * alpha)
    else:
        expected = 0.5 * math.erfc(t / (alpha * math.sqrt(2)))
    torch.manual_seed(0)
    freq = _flip_frequency(op, explore, n)
    assert freq == pytest.approx(expected, abs=_binomial_tolerance(expected, n))


def test_per_entry_noise_flip_probability():
    """z = 2 with only A_00 = 1 and o = 0: Q_hat(a) = (1 + e_a) Lambda_a,00, e_a independent.

    Lambda_00 = (1.3, 1.0): a = 1 wins when 1 + e_1 > 1.3 (1 + e_0), e ~ U(-1, 1) i.i.d.
    P = area of {(e0, e1) in [-1, 1]^2 : e_1 > 0.3 + 1.3 e_0} / 4.
    A shared (scalar) eps would never flip this case: (1 + eps) scales both alike.
    """
    psi = torch.zeros(2, 2)
    lam = torch.tensor([[1.3, 5.0, -7.0], [1.0, -5.0, 9.0]])  # off-A entries must not matter
    A = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    op = _hand_made(psi, lam, o=torch.zeros(2), A=A)
    # e_1 ranges over [-1, 1]; the line e_1 = 0.3 + 1.3 e_0 crosses e_1 = 1 at e_0 = 7/13
    # and e_1 = -1 at e_0 = -1: area above it = int_{-1}^{7/13} (1 - 0.3 - 1.3 e_0) de_0
    a, b = -1.0, 7.0 / 13.0
    area = 0.7 * (b - a) - 0.65 * (b**2 - a**2)
    expected = area / 4.0
    n = 40_000
    explore = LambdaNoiseExploration(op, noise="per_entry", alpha_init=1.0, alpha_end=1.0)
    torch.manual_seed(1)
    freq = _flip_frequency(op, explore, n)
    assert freq == pytest.approx(expected, abs=_binomial_tolerance(expected, n))
    shared = LambdaNoiseExploration(op, noise="uniform", alpha_init=0.99, alpha_end=0.99)
    assert _flip_frequency(op, shared, 4_000) == 0.0


# ------------------------------------------------------------- variance bonus
def test_occupancy_covariance_of_a_markov_chain():
    """psi and Lambda of an exact discounted sum: cov equals the occupancy-weighted covariance."""
    gamma = 0.8
    P = torch.tensor([[0.2, 0.8, 0.0], [0.0, 0.5, 0.5], [0.6, 0.0, 0.4]], dtype=torch.float64)
    phi = torch.tensor([[1.0, 0.0], [0.5, 2.0], [-1.0, 1.0]], dtype=torch.float64)
    occupancy = torch.linalg.inv(torch.eye(3, dtype=torch.float64) - gamma * P)  # sum_t gamma^t P^t
    psi = occupancy @ phi
    lam = torch.einsum("sk,ki,kj->sij", occupancy, phi, phi)
    mean, cov = occupancy_covariance(psi, pack_symmetric(lam), gamma)
    d = (1 - gamma) * occupancy  # rows are probability distributions
    torch.testing.assert_close(d.sum(-1), torch.ones(3, dtype=torch.float64))
    centred = phi.unsqueeze(0) - mean.unsqueeze(1)  # [s, k, z]
    expected = torch.einsum("sk,ski,skj->sij", d, centred, centred)
    torch.testing.assert_close(mean, d @ phi)
    torch.testing.assert_close(cov, expected)
    assert (torch.linalg.eigvalsh(cov) > -1e-12).all()


def test_variance_bonus_closed_form():
    """Linear reward (A = 0): sigma^2 = o^T C o exactly; kappa trades Q for sigma."""
    gamma = 0.5
    z = 2
    # occupancy moments of phi_0: action 0 always 1 (no spread); action 1 mean 0.9, E[phi_0^2] 1.8
    m0, s0 = torch.tensor([1.0, 0.0]), torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    m1, s1 = torch.tensor([0.9, 0.0]), torch.tensor([[1.8, 0.0], [0.0, 0.0]])
    psi = torch.stack([m0, m1]) / (1 - gamma)
    lam = pack_symmetric(torch.stack([s0, s1])) / (1 - gamma)
    op = _hand_made(psi, lam, o=torch.tensor([1.0, 0.0]), A=torch.zeros(z, z))
    # per-step reward phi_0: action 0 mean 1.0, std 0; action 1 mean 0.9, std sqrt(1.8 - 0.81)
    std1 = math.sqrt(1.8 - 0.81)
    td = TensorDict({"observation": torch.zeros(3, 1)}, [3])
    explore = VarianceBonusExploration(op, gamma=gamma, kappa_init=0.0, kappa_end=0.0)
    out = explore(op(td.clone()))
    torch.testing.assert_close(
        out["reward_std"][0], torch.tensor([0.0, std1]), atol=1e-4, rtol=1e-4
    )
    assert (out["action"].argmax(-1) == 0).all()  # kappa = 0: greedy (Q0 = 2.0 > Q1 = 1.8)
    # the bonus kappa * std1 / (1 - gamma) overtakes the gap 0.2 when kappa > 0.1 / std1
    threshold = 0.1 / std1
    for kappa, best in ((0.9 * threshold, 0), (1.1 * threshold, 1)):
        explore = VarianceBonusExploration(op, gamma=gamma, kappa_init=kappa, kappa_end=kappa)
        out = explore(op(td.clone()))
        assert (out["action"].argmax(-1) == best).all(), kappa


def test_variance_bonus_uses_quadratic_gradient():
    """With A != 0 the delta-method gradient is o + beta (A + A^T) m."""
    op = _model(z=3)
    explore = VarianceBonusExploration(op, gamma=0.9)
    td = op(_obs(16))
    sigma = explore.reward_std(td["psi"], td["lambda"])
    mean, cov = occupancy_covariance(td["psi"], td["lambda"], 0.9)
    A = op.reward.matrix()
    g = op.reward.o + mean @ (A + A.T)
    var = torch.einsum("...i,...ij,...j->...", g, cov, g)
    torch.testing.assert_close(sigma, var.clamp_min(0).sqrt())


def test_docstring_examples_run():
    result = doctest.testmod(exploration_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


# ------------------------------------------------------------------ collectors
def _policy(kind="lambda", alpha=3.0):
    op = make_sf_mlp(4, 4, feature_dim=3)
    with torch.no_grad():
        op.reward.o.normal_()
        op.reward.L.normal_()
        op.reward.R.normal_()
    if kind == "lambda":
        explore = LambdaNoiseExploration(
            op, alpha_init=alpha, alpha_end=0.0, annealing_num_steps=10**6
        )
    else:
        explore = VarianceBonusExploration(op, gamma=0.99, kappa_init=alpha)
    return op, explore, TensorDictSequential(op, explore)


def _clean_q(op, data):
    return op.action_values(data["psi"], data["lambda"]).detach()


@pytest.mark.parametrize("kind", ["lambda", "bonus"])
def test_single_process_collector(kind):
    torch.manual_seed(0)
    op, explore, policy = _policy(kind)
    env = AxesEnv(16, "hard", seed=0)
    collector = Collector(
        env, policy, frames_per_batch=256, total_frames=512, auto_register_policy_transforms=False
    )
    for data in collector:
        action = data["action"]
        assert action.shape == (16, 16, 4) and (action.sum(-1) == 1).all()
        assert torch.equal(action.argmax(-1), data["action_value"].argmax(-1))
        # the collected values are the exploratory ones, not the operator's greedy ones
        clean = _clean_q(op, data)
        assert not torch.allclose(data["action_value"], clean)
        explore.step(data.numel())
    collector.shutdown()
    assert explore.annealed_value.item() < (3.0 if kind == "lambda" else 3.0 + 1e-9)


def _axes_env():
    return AxesEnv(8, "hard", seed=0)


@pytest.mark.slow
def test_multi_process_collector_syncs_alpha():
    """Workers explore with alpha; after alpha = 0 and a weight update they act greedily."""
    torch.manual_seed(0)
    op, explore, policy = _policy("lambda", alpha=3.0)
    collector = MultiSyncCollector(
        [_axes_env, _axes_env],
        policy,
        frames_per_batch=128,
        total_frames=128 * 6,
        auto_register_policy_transforms=False,
    )
    try:
        noisy, greedy = [], []
        for i, data in enumerate(collector):
            assert torch.equal(data["action"].argmax(-1), data["action_value"].argmax(-1))
            match = torch.allclose(data["action_value"], _clean_q(op, data), atol=1e-5)
            (noisy if i < 2 else greedy).append(match)
            if i == 1:
                explore.alpha.zero_()
                collector.update_policy_weights_()
        # batch 2 may still have been collected with the old weights (sync collector
        # prefetches at most one batch); later ones must be greedy
        assert noisy == [False, False]
        assert all(greedy[1:]), greedy
    finally:
        collector.shutdown()


# -------------------------------------------------------------------- config wiring
@pytest.mark.parametrize(
    "path, value, allowed",
    [
        ("exploration.kind", "boltzmann", "one of"),
        ("exploration.alpha_init", -0.5, "a number >= 0"),
        ("exploration.alpha_end", 5.0, "<= exploration.alpha_init"),
        ("exploration.kappa_end", 2.0, "<= exploration.kappa_init"),
        ("env.random_region", "y>0", "one of"),
        ("env.random_prob", 1.5, "in [0, 1]"),
    ],
)
def test_config_validation(path, value, allowed):
    cfg = TrainConfig()
    section, name = path.split(".")
    setattr(getattr(cfg, section), name, value)
    with pytest.raises(ConfigError, match=path.replace(".", r"\.")) as err:
        validate(cfg)
    assert allowed in str(err.value)


def test_config_random_region_only_on_axes():
    cfg = TrainConfig(env=ReacherEnvConfig())
    with pytest.raises(ConfigError, match=r"env\.random_region is an option of env.name='axes'"):
        cfg.env.random_region = "x>0"
    cfg = TrainConfig()
    cfg.env.random_region = "x>0"
    validate(cfg)  # half-random Axes


@pytest.mark.parametrize(
    "kind, cls, noise",
    [
        ("lambda_uniform", LambdaNoiseExploration, "uniform"),
        ("lambda_gaussian", LambdaNoiseExploration, "gaussian"),
        ("lambda_per_entry", LambdaNoiseExploration, "per_entry"),
        ("variance_bonus", VarianceBonusExploration, None),
    ],
)
def test_make_exploration_picks_the_module(kind, cls, noise):
    cfg = TrainConfig()
    cfg.exploration.kind = kind
    validate(cfg)
    env = builders.make_env(cfg.env, num_envs=4, seed=0)
    model = builders.make_model(cfg, env)
    policy, explore = builders.make_exploration(cfg, model, frames=123)
    assert type(explore) is cls and explore.annealing_num_steps == 123
    assert policy[0] is model and policy[1] is explore
    if noise is not None:
        assert explore.noise == noise
        assert explore.alpha.item() == pytest.approx(cfg.exploration.alpha_init)
    else:
        assert explore.gamma == cfg.loss.gamma
    td = policy(env.reset())
    assert (td["action"].sum(-1) == 1).all()


def test_make_exploration_rejects_linear_model():
    cfg = TrainConfig()
    cfg.exploration.kind = "lambda_uniform"
    cfg.model.beta = 0.0
    env = builders.make_env(cfg.env, num_envs=4, seed=0)
    model = builders.make_model(cfg, env)
    with pytest.raises(ConfigError, match="exploration.kind must be 'egreedy'"):
        builders.make_exploration(cfg, model)


# ------------------------------------------- shared keys and action selection
@pytest.mark.parametrize("cls", [LambdaNoiseExploration, VarianceBonusExploration])
def test_exploration_follows_the_operator_keys_and_mask(cls):
    op = _model()
    op.set_keys(psi="my_psi", lambda_="my_lambda", action_mask="mask")
    kwargs = {"gamma": 0.9} if cls is VarianceBonusExploration else {"alpha_init": 2.0}
    explore = cls(op, **kwargs)
    assert explore.keys == op.keys and explore.psi_key == "my_psi"
    assert explore.in_keys == ["my_psi", "my_lambda", "mask"]
    n = 400
    mask = torch.zeros(n, 4, dtype=torch.bool)
    mask[:, 2:] = True  # only actions 2 and 3 are allowed
    td = _obs(n).set("mask", mask)
    with set_exploration_type(ExplorationType.RANDOM):
        out = TensorDictSequential(op, explore)(td)
    assert set(out["action"].argmax(-1).unique().tolist()) <= {2, 3}
    assert out["action"].sum(-1).eq(1).all()


def test_exploration_picks_one_action_on_ties():
    psi = torch.zeros(3, 2)  # every action has the same psi and Lambda: Q ties exactly
    op = _hand_made(psi, torch.zeros(3, 3), o=torch.ones(2), A=torch.eye(2))
    explore = VarianceBonusExploration(op, gamma=0.5)
    td = TensorDict({"observation": torch.randn(5, 1)}, [5])
    with set_exploration_type(ExplorationType.RANDOM):
        out = TensorDictSequential(op, explore)(td)
    assert out["action"].sum(-1).tolist() == [1] * 5
    assert out["action"].argmax(-1).tolist() == [0] * 5


def test_exploration_key_overrides_still_work():
    op = _model()
    explore = LambdaNoiseExploration(op, alpha_init=0.0, alpha_end=0.0, action_key="explored")
    assert explore.keys.action == "explored" and op.keys.action == "action"
    with set_exploration_type(ExplorationType.RANDOM):
        out = TensorDictSequential(op, explore)(_obs(8))
    # alpha = 0: the explored action is the operator's greedy one, under its own key
    assert torch.equal(out["explored"], out["action"])
