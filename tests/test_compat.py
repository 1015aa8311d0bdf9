"""torchrl_sosf._compat: each shim over a private TorchRL/tensordict internal, checked
against the upstream behaviour it relies on. A failure here means TorchRL (or
tensordict) changed underneath: fix the shim, not the test."""

from __future__ import annotations

import inspect
import json

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.envs import EnvBase, FrameSkipTransform, TransformedEnv
from torchrl.envs.transforms import ObservationNorm
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, LossModule, SoftUpdate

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


def test_native_frame_skip_stops_envbase_wrapping_in_a_frame_skip_transform():
    assert EnvBase._has_frame_skip is False  # the flag EnvBase's metaclass reads

    class Skipping(_Counter):
        def __init__(self):
            super().__init__()
            self.frame_skip = 2  # in __dict__, where the metaclass looks
            self.steps = 0

        def _step(self, td):
            self.steps += 1
            return super()._step(td)

    wrapped = Skipping()  # without the flag: wrapped, the action would be repeated twice over
    assert isinstance(wrapped, TransformedEnv)
    assert isinstance(wrapped.transform, FrameSkipTransform)
    wrapped.rollout(3)
    assert wrapped.base_env.steps == 6  # the transform repeats each step
    native = _compat.native_frame_skip(type("Native", (Skipping,), {}))()
    assert type(native).__name__ == "Native" and native.frame_skip == 2
    native.rollout(3)
    assert native.steps == 3  # left as it is: its own _step is the whole (repeated) step


def test_missing_tolerance_lets_a_transforms_call_skip_absent_keys():
    t = ObservationNorm(loc=0.0, scale=1.0, in_keys=["x"])
    without_x = TensorDict(y=torch.zeros(2))
    with pytest.raises(KeyError):  # the default: an absent in_key is an error ...
        t._call(without_x.clone())
    with _compat.missing_tolerance(t, True):
        assert t.missing_tolerance is True
        assert set(t._call(without_x.clone()).keys()) == {"y"}  # ... here it passes through
    assert t.missing_tolerance is False  # the previous mode is back
    t.set_missing_tolerance(True)
    with _compat.missing_tolerance(t, True):
        pass
    assert t.missing_tolerance is True  # an unchanged mode stays as it was


def test_inner_step_is_the_transition_envbase_step_post_processes():
    assert "_step" in EnvBase.__abstractmethods__  # the hook every env defines
    env = _Counter()
    td = env.reset()
    td["action"] = env.action_spec.rand()
    step = _compat.inner_step(env)
    assert step.__func__ is _Counter._step and step.__self__ is env and step.__name__ == "_step"
    inner = step(td.clone())
    assert "next" not in inner.keys() and env.calls == []  # no post-processing ran
    stepped = env.step(td.clone())
    assert env.calls == ["_step_proc_data"]  # step = _step, then its post-processing
    assert (stepped["next"].select(*inner.keys()) == inner).all()


@pytest.mark.parametrize("shape", [(1, 120, 160, 3), (3, 7, 5, 3)])
def test_bilinear_aa_resize_into_is_interpolates_kernel_bit_for_bit(shape):
    assert hasattr(torch.ops.aten, "_upsample_bilinear2d_aa")
    torch.manual_seed(0)
    src = torch.randint(0, 256, shape, dtype=torch.uint8).permute(0, 3, 1, 2)  # channels last
    size = [84, 84] if shape[1] > 84 else [4, 3]
    buffer = torch.zeros(shape[0] + 2, 3, *size, dtype=torch.uint8)
    out = buffer[1 : 1 + shape[0]]  # a view into a larger buffer, as the Doom envs pass
    ptr = out.data_ptr()
    _compat.bilinear_aa_resize_into(src, size, out)
    ref = F.interpolate(src, size=tuple(size), mode="bilinear", antialias=True, align_corners=False)
    assert out.data_ptr() == ptr and torch.equal(buffer[1 : 1 + shape[0]], ref)
    assert not buffer[0].any() and not buffer[-1].any()  # written into the view only
    src_f = src.float()
    out_f = torch.empty(shape[0], 3, *size)
    _compat.bilinear_aa_resize_into(src_f, size, out_f)
    ref_f = F.interpolate(src_f, size=tuple(size), mode="bilinear", antialias=True)
    assert torch.equal(out_f, ref_f)


def test_tensor_storage_shims_dump_and_load_the_filled_rows_only(tmp_path):
    data = TensorDict(
        x=torch.arange(6.0).view(3, 2), y=torch.ones(3, 1, dtype=torch.int64), batch_size=[3]
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    buffer.extend(data)
    storage = buffer.storage
    full = _compat.tensor_storage_data(storage)
    assert full is storage._storage and full.shape == (10,) and len(storage) == 3
    with _compat.tensor_storage_rows(storage, len(storage)):
        assert _compat.tensor_storage_data(storage).shape == (3,)
        buffer.dumps(tmp_path)
    assert _compat.tensor_storage_data(storage) is full  # put back
    meta = json.loads((tmp_path / "storage" / "storage_metadata.json").read_text())
    assert meta["len"] == 3 and not meta["is_pytree"]  # the fields _load_buffer reads
    rows = TensorDict.load_memmap(tmp_path / "storage")
    assert rows.shape == (3,)  # only the filled rows were written

    fresh = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    assert not fresh.storage.initialized
    _compat.tensor_storage_init(fresh.storage, rows[0])
    assert fresh.storage.initialized
    assert _compat.tensor_storage_data(fresh.storage)["x"].shape == (10, 2)
    with _compat.tensor_storage_rows(fresh.storage, rows.shape[0]):
        fresh.loads(tmp_path)
    assert _compat.tensor_storage_data(fresh.storage).shape == (10,)  # full capacity kept
    assert len(fresh) == 3
    assert (fresh[:].select("x", "y") == data).all()
    with pytest.raises(RuntimeError), _compat.tensor_storage_rows(storage, 2):
        raise RuntimeError("a failed dump")
    assert _compat.tensor_storage_data(storage) is full  # put back on an error too


def test_module_casts_and_moves_go_through_apply():
    # SecondOrderSFLoss overrides nn.Module._apply to drop its caches on a cast or move
    assert list(inspect.signature(torch.nn.Module._apply).parameters)[:2] == ["self", "fn"]

    class Recording(LossModule):
        def __init__(self):
            super().__init__()
            self.lin = torch.nn.Linear(2, 2)
            self.applied = 0

        def _apply(self, fn, *args, **kwargs):
            self.applied += 1
            return super()._apply(fn, *args, **kwargs)

        def forward(self, td):
            return td

    loss = Recording()
    for cast in (
        lambda m: m.double(),
        lambda m: m.float(),
        lambda m: m.to(torch.float64),
        lambda m: m.to("cpu"),
        lambda m: m.cpu(),
    ):
        before = loss.applied
        cast(loss)
        assert loss.applied == before + 1
    assert loss.lin.weight.dtype == torch.float64


def test_reduce_loss_and_priority_weight_are_losses_reduction_and_weights():
    """LossModule._reduce_loss: reduction, weighted mean sum(w l) / sum(w); and
    _maybe_get_priority_weight: the sampler's weights at the priority_weight key."""
    from torchrl.modules import QValueActor
    from torchrl.objectives import DQNLoss

    from torchrl_sosf._compat import priority_weight, reduce_loss

    loss = DQNLoss(
        QValueActor(torch.nn.Linear(3, 2), action_space="one-hot"), action_space="one-hot"
    )
    per_sample = torch.tensor([1.0, 2.0, 3.0, 6.0])
    td = TensorDict({"priority_weight": torch.tensor([0.0, 1.0, 1.0, 2.0])}, [4])
    weights = priority_weight(loss, td)
    torch.testing.assert_close(weights, td["priority_weight"])
    assert priority_weight(loss, TensorDict({}, [4])) is None
    torch.testing.assert_close(reduce_loss(loss, per_sample, td), torch.tensor(3.0))
    torch.testing.assert_close(reduce_loss(loss, per_sample, td, weights), torch.tensor(17.0 / 4))
    loss.reduction = "sum"
    torch.testing.assert_close(reduce_loss(loss, per_sample, td), torch.tensor(12.0))
    loss.reduction = "none"
    torch.testing.assert_close(reduce_loss(loss, per_sample, td), per_sample)


def test_metaworld_shims_fix_the_task_and_move_the_goal():
    pytest.importorskip("metaworld")
    import numpy as np
    from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3

    env = SawyerReachEnvV3()
    with pytest.raises(Exception):  # without a task, Metaworld refuses to reset
        env.reset()
    puck, goal = np.array([0.0, 0.6, 0.02]), np.array([0.1, 0.8, 0.2])
    _compat.metaworld_fix_task(env, np.concatenate([puck, goal]))
    for _ in range(2):  # frozen: every reset keeps the goal, and observes it
        obs, _ = env.reset()
        assert np.allclose(env._target_pos, goal) and np.allclose(obs[-3:], goal)
    other = np.array([-0.1, 0.7, 0.25])
    _compat.metaworld_set_goal(env, other)
    assert np.allclose(env._get_obs()[-3:], other)  # the env now observes the new goal
    # the previous observation the next step stacks: the state now, without the goal
    assert np.allclose(env._prev_obs, env._get_curr_obs_combined_no_goal())
    env.close()
