"""EzGreedyModule: temporally-extended epsilon-greedy (random actions held for zeta(mu) steps)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Categorical, OneHot
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule

from torchrl_sosf._compat import anneal
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate
from torchrl_sosf.modules import EzGreedyModule
from torchrl_sosf.modules.ez_greedy import zeta_probabilities


def _greedy(batch: int, n: int = 4, index: int = 0) -> TensorDict:
    action = torch.zeros(batch, n, dtype=torch.long)
    action[:, index] = 1
    return TensorDict(action=action, batch_size=[batch])


def _run_lengths(sequence: list[int]) -> list[int]:
    lengths, current = [], 1
    for a, b in zip(sequence, sequence[1:]):
        if a == b:
            current += 1
        else:
            lengths.append(current)
            current = 1
    return lengths


def test_zeta_probabilities_closed_form():
    p = zeta_probabilities(2.0, 3)
    expected = torch.tensor([1.0, 1 / 4, 1 / 9], dtype=torch.float64)
    torch.testing.assert_close(p, expected / expected.sum())
    assert zeta_probabilities(1.5, 1).tolist() == [1.0]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(mu=-1.0), "mu must be a finite number >= 0"),
        (dict(mu=float("nan")), "mu must be a finite number >= 0"),
        (dict(max_duration=0), "max_duration must be a positive int"),
        (dict(max_duration=2.5), "max_duration must be a positive int"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EzGreedyModule(OneHot(4), **kwargs)


def test_eps_zero_keeps_the_greedy_action():
    explore = EzGreedyModule(OneHot(4), eps_init=0.0, eps_end=0.0)
    for _ in range(20):
        td = explore(_greedy(8, index=2))
        assert (td["action"].argmax(-1) == 2).all()
    assert (explore.remaining == 0).all()


def test_deterministic_exploration_type_is_a_no_op():
    explore = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = explore(_greedy(16, index=1))
    assert (td["action"].argmax(-1) == 1).all()
    assert explore.remaining is None  # not even the state was touched


def test_a_started_hold_repeats_its_action_for_the_drawn_duration():
    torch.manual_seed(0)
    # eps = 1: every step that is not held starts a hold, so the action sequence is a
    # concatenation of runs, each of one random action repeated for its duration
    explore = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0, mu=0.0, max_duration=5)
    actions, remaining = [], []
    for _ in range(400):
        before = None if explore.remaining is None else explore.remaining.clone()
        td = explore(_greedy(1))
        actions.append(int(td["action"].argmax(-1)))
        remaining.append(int(explore.remaining))
        if before is not None and before.item() > 0:
            assert actions[-1] == actions[-2]  # a held step repeats the action
            assert remaining[-1] == before.item() - 1
    # a hold of duration n counts n-1, ..., 0 down; its steps all have one action
    starts = [i for i in range(len(actions)) if i == 0 or remaining[i - 1] == 0]
    durations = [remaining[i] + 1 for i in starts]
    assert set(durations) == {1, 2, 3, 4, 5}
    for i, n in zip(starts[:-1], durations[:-1]):
        assert len(set(actions[i : i + n])) == 1


def test_durations_follow_the_zeta_law():
    torch.manual_seed(1)
    mu, top = 2.0, 6
    explore = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0, mu=mu, max_duration=top)
    counts = torch.zeros(top)
    free = torch.ones(64, dtype=torch.bool)  # before the first call nothing is held
    for _ in range(4000):
        explore(_greedy(64))
        # eps = 1: every free env started a hold of n steps and has n - 1 left
        counts += torch.bincount(explore.remaining[free], minlength=top).float()
        free = explore.remaining == 0
    freq = counts / counts.sum()
    torch.testing.assert_close(freq, zeta_probabilities(mu, top).float(), atol=0.01, rtol=0.0)


def test_eps_is_the_rate_of_starts_among_free_steps():
    torch.manual_seed(2)
    eps = 0.3
    explore = EzGreedyModule(OneHot(4), eps_init=eps, eps_end=eps, max_duration=1)
    changed = 0.0
    for _ in range(200):
        td = explore(_greedy(100, index=0))
        changed += (td["action"].argmax(-1) != 0).float().mean().item()
    # max_duration = 1 is epsilon-greedy; a random draw keeps action 0 a quarter of the time
    assert abs(changed / 200 - eps * 0.75) < 0.02


def test_random_steps_outnumber_eps_with_long_holds():
    torch.manual_seed(3)
    eps = 0.1
    explore = EzGreedyModule(OneHot(4), eps_init=eps, eps_end=eps, mu=0.0, max_duration=9)
    changed = 0.0
    for _ in range(400):
        changed += (explore(_greedy(50))["action"].argmax(-1) != 0).float().mean().item()
    # renewal: a free step starts a hold of mean 5 steps with probability eps, so the
    # share of random steps is 5 eps / (5 eps + 1 - eps) = 0.357, 3/4 of them change it
    expected = 0.75 * (5 * eps) / (5 * eps + 1 - eps)
    assert abs(changed / 400 - expected) < 0.03, changed / 400


def test_is_init_drops_the_held_action():
    torch.manual_seed(4)
    explore = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0, mu=0.0, max_duration=50)
    explore(_greedy(4))
    explore.eps.fill_(0.0)  # no new holds: only a drop can bring the greedy action back
    td = _greedy(4, index=3)
    td["is_init"] = torch.tensor([[True], [False], [True], [False]])
    before = explore.remaining.clone()
    out = explore(td)
    assert (explore.remaining[[0, 2]] == 0).all()
    assert (out["action"][[0, 2]].argmax(-1) == 3).all()
    # the others go on with their hold (or were done with it)
    assert (explore.remaining[[1, 3]] == (before[[1, 3]] - 1).clamp(min=0)).all()


def test_new_batch_shape_starts_afresh_and_categorical_actions_work():
    explore = EzGreedyModule(Categorical(5), eps_init=1.0, eps_end=1.0, mu=0.0, max_duration=4)
    explore(TensorDict(action=torch.zeros(3, dtype=torch.long), batch_size=[3]))
    td = explore(TensorDict(action=torch.zeros(7, dtype=torch.long), batch_size=[7]))
    assert explore.remaining.shape == (7,) and td["action"].shape == (7,)
    assert ((td["action"] >= 0) & (td["action"] < 5)).all()
    explore.reset_holds()
    assert explore.remaining is None


def test_annealing_is_egreedy_s():
    a = EGreedyModule(OneHot(4), eps_init=1.0, eps_end=0.1, annealing_num_steps=100)
    b = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=0.1, annealing_num_steps=100)
    a.step(37)
    anneal(b, 37)
    torch.testing.assert_close(a.eps, b.eps)
    assert "eps" in b.state_dict() and "held" not in b.state_dict()


def test_config_builds_it_for_linear_and_second_order_models():
    for beta in (1.0, 0.0):
        cfg = TrainConfig()
        cfg.exploration.kind = "ez_greedy"
        cfg.exploration.ez_mu = 1.5
        cfg.exploration.ez_max_duration = 7
        cfg.model.beta = beta
        env = builders.make_env(cfg.env, num_envs=4, seed=0)
        model = builders.make_model(cfg, env)
        policy, explore = builders.make_exploration(cfg, model)
        assert isinstance(explore, EzGreedyModule)
        assert (explore.mu, explore.max_duration) == (1.5, 7)
        assert isinstance(policy, TensorDictSequential)
        assert builders.annealed_values(explore) == {"epsilon": 1.0}
        td = policy(env.reset())
        assert td["action"].shape == (4, 4)
        env.close()


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("ez_mu", -0.5, "exploration.ez_mu"),
        ("ez_max_duration", 0, "exploration.ez_max_duration"),
    ],
)
def test_config_validation_names_the_field(field, value, message):
    cfg = TrainConfig()
    cfg.exploration.kind = "ez_greedy"
    setattr(cfg.exploration, field, value)
    with pytest.raises(ConfigError, match=message):
        validate(cfg)
