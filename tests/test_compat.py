"""torchrl_sosf._compat: each shim over a private TorchRL/tensordict internal, checked
against the upstream behaviour it relies on. A failure here means TorchRL (or
tensordict) changed underneath: fix the shim, not the test."""

from __future__ import annotations

import inspect

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import OneHot
from torchrl.envs import EnvBase
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from torchrl_sosf import _compat
from torchrl_sosf.envs import AxesEnv


def test_new_tensordict_is_tensordicts_unchecked_constructor():
    assert hasattr(TensorDict, "_new_unsafe")  # the shim falls back silently otherwise
    x, done = torch.randn(5, 3), torch.zeros(5, 1, dtype=torch.bool)
    fast = _compat.new_tensordict({"x": x, "done": done}, batch_size=torch.Size([5]))
    checked = TensorDict({"x": x, "done": done}, batch_size=[5])
    assert type(fast) is TensorDict and fast.batch_size == checked.batch_size
    assert (fast == checked).all()
    assert fast["x"] is x  # no copy, no check: what the envs' hot path relies on


class _Counter(EnvBase):
    """A tiny env recording which of EnvBase's private hooks run."""

    def __init__(self):
        from torchrl.data import Categorical, Composite, Unbounded

        super().__init__(batch_size=(2,))
        self.observation_spec = Composite(count=Unbounded(shape=(2, 1)), shape=(2,))
        self.action_spec = Categorical(2, shape=(2,))
        self.reward_spec = Unbounded(shape=(2, 1))
        self.calls = []

    def _step_proc_data(self, next_tensordict_out):
        self.calls.append("_step_proc_data")
        return super()._step_proc_data(next_tensordict_out)

    def _out(self, count):
        false = torch.zeros(2, 1, dtype=torch.bool)
        return TensorDict(
            count=count, reward=count.clone(), done=false, terminated=false, truncated=false
        ).auto_batch_size_(1)

    def _reset(self, td=None):
        return self._out(torch.zeros(2, 1)).exclude("reward")

    def _step(self, td):
        return self._out(td["count"] + 1)

    def _set_seed(self, seed):
        pass


def test_envbase_output_hooks_exist_and_are_called_as_overridden(monkeypatch):
    # the names and signatures EnvOutputHooks overrides
    assert list(inspect.signature(EnvBase._step_proc_data).parameters) == [
        "self",
        "next_tensordict_out",
    ]
    assert list(inspect.signature(EnvBase._complete_done).parameters) == ["done_spec", "data"]
    env = _Counter()
    env.rollout(3)
    assert env.calls.count("_step_proc_data") == 3  # EnvBase.step goes through the hook

    class Skipping(_compat.EnvOutputHooks, _Counter):
        def _owns_output(self, data):
            return True

    skipping = Skipping()
    calls = []
    orig = EnvBase._complete_done

    def spy(done_spec, data):
        calls.append(1)
        return orig(done_spec, data)

    monkeypatch.setattr(EnvBase, "_complete_done", staticmethod(spy))
    _Counter().rollout(2)
    assert calls  # the base class does call _complete_done on reset and step ...
    calls.clear()
    rollout = skipping.rollout(2)
    assert not calls  # ... and the override replaces it
    monkeypatch.undo()
    assert skipping.calls == []  # the skipping hook did not call the base one
    assert rollout["next", "count"].flatten().tolist() == [1.0, 2.0, 1.0, 2.0]


def test_collector_trajectory_state_continues_the_episodes_exactly():
    def collector(env):
        return Collector(env, None, frames_per_batch=16, total_frames=-1)

    torch.manual_seed(0)
    env = AxesEnv(batch_size=(4,), seed=0, max_steps=3)
    ref = collector(env)
    it = iter(ref)
    next(it)
    assert isinstance(ref._carrier, TensorDict) and hasattr(ref._traj_pool, "load_state_dict")
    state = _compat.collector_trajectory_state(ref)
    env_rng, torch_rng = env.rng.get_state(), torch.get_rng_state()
    expected = next(it)
    ref.shutdown()

    env2 = AxesEnv(batch_size=(4,), seed=123, max_steps=3)
    resumed = collector(env2)
    _compat.load_collector_trajectory_state(resumed, state)
    env2.rng.set_state(env_rng)
    torch.set_rng_state(torch_rng)
    got = next(iter(resumed))
    resumed.shutdown()
    # same transitions and the same trajectory ids: mid-episode state carried over
    assert (got == expected).all()
    assert torch.equal(got["collector", "traj_ids"], expected["collector", "traj_ids"])


@pytest.mark.parametrize("frames", [1, 7, 1024, 5000])
def test_anneal_matches_egreedy_step_bit_for_bit(frames):
    def module():
        return EGreedyModule(OneHot(4), eps_init=1.0, eps_end=0.05, annealing_num_steps=3000)

    stock, fast = module(), module()
    for _ in range(3):  # several calls, crossing the end of the annealing for the larger ones
        stock.step(frames)
        _compat.anneal(fast, frames)
        assert torch.equal(stock.eps, fast.eps), (stock.eps.item(), fast.eps.item())


def test_anneal_leaves_other_modules_to_their_own_step():
    class Custom(EGreedyModule):
        def step(self, frames=1):
            self.eps.fill_(0.5)

    m = Custom(OneHot(4), eps_init=1.0, eps_end=0.1, annealing_num_steps=10)
    _compat.anneal(m, 3)
    assert m.eps.item() == 0.5


def _dqn_loss(seed):
    torch.manual_seed(seed)
    actor = QValueActor(MLP(3, 2, num_cells=[8, 8]), in_keys=["obs"], spec=OneHot(2))
    return DQNLoss(actor, action_space="one_hot")


def test_target_update_matches_softupdate_bit_for_bit():
    a, b = _dqn_loss(0), _dqn_loss(0)
    ua, ub = SoftUpdate(a, tau=0.1), SoftUpdate(b, tau=0.1)
    # the private attributes the shim reads
    assert set(ua._sources.keys()) == {"value_network_params"}
    assert all(k.startswith("target_") for k in ua._targets.keys())
    for step in range(8):
        if step == 5:  # new parameter tensors: the shim's cached leaf lists must follow
            a.double(), b.double()
        for loss in (a, b):  # move the sources identically
            with torch.no_grad():
                for p in loss.value_network_params.values(True, True):
                    p.add_(torch.sin(p * 3.0 + step))
        ua.step()
        _compat.target_update(ub)
        ta = list(a.target_value_network_params.values(True, True))
        tb = list(b.target_value_network_params.values(True, True))
        assert all(torch.equal(x, y) for x, y in zip(ta, tb))
    assert ta[0].dtype == torch.float64
    # the targets did move towards the sources (the test is not vacuous)
    assert not torch.equal(ta[0], next(iter(a.value_network_params.values(True, True))))


def test_target_update_leaves_hard_updates_to_their_own_step():
    loss = _dqn_loss(0)
    updater = HardUpdate(loss, value_network_update_interval=2)
    _compat.target_update(updater)
    assert updater.counter == 1


def test_qvaluemodule_hooks_that_argmax_qvalue_module_overrides():
    from torchrl.modules import QValueModule

    for name, params in (("_one_hot", ["value"]), ("_default_action_value", ["values", "action"])):
        assert isinstance(inspect.getattr_static(QValueModule, name), staticmethod), name
        assert list(inspect.signature(getattr(QValueModule, name)).parameters) == params
    calls = []

    class Recording(QValueModule):
        @staticmethod
        def _one_hot(value):
            calls.append("_one_hot")
            return QValueModule._one_hot(value)

        @staticmethod
        def _default_action_value(values, action):
            calls.append("_default_action_value")
            return QValueModule._default_action_value(values, action)

    Recording("one-hot")(torch.tensor([[1.0, 2.0]]))
    assert calls == ["_one_hot", "_default_action_value"]  # forward goes through both
    # the stock one-hot on a tie has several ones: why the override exists
    assert QValueModule("one-hot")(torch.tensor([[3.0, 3.0]]))[0].tolist() == [[1, 1]]


def test_argmax_qvalue_module_one_action_on_ties_and_masks():
    tie = torch.tensor([[1.0, 3.0, 3.0], [2.0, 2.0, 2.0]])
    action, _, chosen = _compat.ArgmaxQValueModule("one-hot")(tie)
    assert action.tolist() == [[0, 1, 0], [1, 0, 0]]
    assert chosen.tolist() == [[3.0], [2.0]]
    masked = _compat.ArgmaxQValueModule(
        "one-hot", action_mask_key="mask", out_keys=["action", "action_value", "chosen"]
    )
    td = TensorDict(
        action_value=torch.tensor([[5.0, 1.0, 1.0]]), mask=torch.tensor([[False, True, True]])
    ).auto_batch_size_(1)
    td = masked(td)
    assert td["action"].tolist() == [[0, 1, 0]] and td["chosen"].tolist() == [[1.0]]
