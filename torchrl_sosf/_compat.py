"""Every private TorchRL / tensordict internal the package relies on, in one place.

TorchRL is pinned below 0.15, yet the pieces below are not public API: each may change in
any release. Keeping them here, each behind a small shim with a test in
``tests/test_compat.py`` that fails when the upstream behaviour changes, turns a silent
breakage into one failing test that names the internal:

* :func:`new_tensordict` - ``TensorDict._new_unsafe`` (a TensorDict of ready tensors,
  without the constructor's checks; the envs' hot path);
* :class:`EnvOutputHooks` - overrides of ``EnvBase._step_proc_data`` /
  ``EnvBase._complete_done`` (envs whose outputs are already complete skip them);
* :func:`collector_trajectory_state` / :func:`load_collector_trajectory_state` - the single
  collector's ``_carrier`` and ``_traj_pool`` (a resumed run continues its episodes);
* :func:`anneal` - ``EGreedyModule.step``'s per-frame loop, done exactly in one pass;
* :func:`target_update` - ``SoftUpdate``'s ``_sources`` / ``_targets``, lerped in one pass
  (``torch._foreach_lerp_``);
* :class:`ArgmaxQValueModule` - overrides of ``QValueModule._one_hot`` /
  ``QValueModule._default_action_value`` (one action on ties);
* :func:`native_frame_skip` - ``EnvBase._has_frame_skip`` (the metaclass does not wrap an
  env that repeats its action itself in a ``FrameSkipTransform``);
* :func:`missing_tolerance` - ``torchrl.envs.transforms.utils._set_missing_tolerance``
  (a transform's reset skips absent keys, as TorchRL's own transforms do);
* :func:`inner_step` - another env's ``EnvBase._step`` (its transition without
  ``EnvBase.step``'s post-processing; a wrapper env post-processes once);
* :func:`bilinear_aa_resize_into` - ``torch.ops.aten._upsample_bilinear2d_aa.out`` (the
  ``uint8`` antialiased bilinear kernel of ``F.interpolate``, written into a buffer);
* :func:`tensor_storage_data` / :func:`tensor_storage_rows` / :func:`tensor_storage_init` -
  ``TensorStorage._storage`` and ``TensorStorage._init`` (a checkpoint writes and reads only
  the filled rows of a replay buffer);
* :func:`reduce_loss` / :func:`priority_weight` - ``LossModule._reduce_loss`` and
  ``LossModule._maybe_get_priority_weight`` (the losses reduce and weight per-sample
  losses exactly as TorchRL's own losses do);
* :func:`metaworld_fix_task` / :func:`metaworld_set_goal` - Metaworld's
  ``SawyerReachEnvV3`` task state (``_last_rand_vec``, ``_freeze_rand_vec``,
  ``_set_task_called``, ``_partially_observable``; ``_target_pos``, ``_prev_obs``,
  ``_get_curr_obs_combined_no_goal``): the Reacher env fixes the goal itself, without
  Metaworld's benchmark task objects.

Not listed: overriding or calling the hooks TorchRL documents for subclasses
(``EnvBase._reset`` / ``_step`` / ``_set_seed``, ``Transform._apply_transform`` / ``_call``
/ ``_reset``). ``nn.Module._apply``, overridden by ``SecondOrderSFLoss`` to drop its caches
on a cast or move, stays there: it is an override on our own subclass (as ``LossModule``'s
own), with no call into another object, and torch has no public hook on casts; the test
``test_module_casts_and_moves_go_through_apply`` fails if torch stops routing them through
it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any, TypeVar

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.transforms.utils import _set_missing_tolerance
from torchrl.modules import EGreedyModule, QValueModule
from torchrl.objectives import LossModule, SoftUpdate

__all__ = [
    "new_tensordict",
    "EnvOutputHooks",
    "collector_trajectory_state",
    "load_collector_trajectory_state",
    "anneal",
    "target_update",
    "ArgmaxQValueModule",
    "native_frame_skip",
    "missing_tolerance",
    "inner_step",
    "bilinear_aa_resize_into",
    "tensor_storage_data",
    "tensor_storage_rows",
    "tensor_storage_init",
    "reduce_loss",
    "priority_weight",
    "metaworld_fix_task",
    "metaworld_set_goal",
]

_EnvType = TypeVar("_EnvType", bound=type)


def new_tensordict(source: dict, batch_size, device=None) -> TensorDict:
    """A TensorDict of ``source``'s tensors, without the constructor's shape/device checks.

    ``TensorDict._new_unsafe``: the caller guarantees that every tensor has the batch
    dims and lives on ``device``. The tensors are used as they are (no copy).

    Examples:
        >>> x = torch.zeros(3, 2)
        >>> done = torch.zeros(3, 1, dtype=torch.bool)
        >>> td = new_tensordict({"x": x, "done": done}, batch_size=torch.Size([3]))
        >>> td.batch_size, td["x"] is x
        (torch.Size([3]), True)
    """
    new = getattr(TensorDict, "_new_unsafe", None)
    if new is None:  # pragma: no cover - a tensordict without it: the checked constructor
        return TensorDict(source, batch_size=batch_size, device=device)
    return new(source, batch_size=batch_size, device=device)


class EnvOutputHooks:
    """Overrides of EnvBase's private output post-processing, for complete outputs.

    A subclass defines ``_owns_output(data) -> bool``; for the outputs it owns (and with
    ``run_type_checks`` off) ``EnvBase._step_proc_data`` and ``EnvBase._complete_done``
    are skipped, for the others they run as usual. Used through
    :class:`~torchrl_sosf.envs.complete_output.CompleteOutputMixin`, whose example shows it.

    Examples:
        >>> hasattr(EnvBase, "_step_proc_data") and hasattr(EnvBase, "_complete_done")
        True
    """

    run_type_checks: bool  # provided by EnvBase

    def _owns_output(self, data) -> bool:  # pragma: no cover - defined by the subclass
        raise NotImplementedError

    def _step_proc_data(self, next_tensordict_out):
        if self.run_type_checks or not self._owns_output(next_tensordict_out):
            return super()._step_proc_data(next_tensordict_out)  # type: ignore[misc]
        return next_tensordict_out

    def _complete_done(self, done_spec, data):  # noqa: D102 - instance-level override
        if self._owns_output(data):
            return data
        return EnvBase._complete_done(done_spec, data)


def collector_trajectory_state(collector) -> dict[str, Any] | None:
    """The single collector's mid-episode state: ``{"carrier", "traj_pool"}`` (``None``
    for a collector without one, e.g. multi-process ones).

    The carrier is the tensordict the next step starts from; TorchRL's own
    ``Collector.state_dict`` does not hold it (its ``load_state_dict`` starts fresh
    trajectories). Together with the env's state it continues the episodes exactly.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sosf.envs import AxesEnv
        >>> collector = Collector(AxesEnv(batch_size=(2,), seed=0), None,
        ...                       frames_per_batch=4, total_frames=8)
        >>> state = collector_trajectory_state(collector)
        >>> sorted(state), state["carrier"].batch_size
        (['carrier', 'traj_pool'], torch.Size([2]))
        >>> collector.shutdown()
    """
    carrier = getattr(collector, "_carrier", None)
    if carrier is None:
        return None
    return {"carrier": carrier.clone(), "traj_pool": collector._traj_pool.state_dict()}


def load_collector_trajectory_state(collector, state: dict[str, Any]) -> None:
    """Restores what :func:`collector_trajectory_state` returned.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sosf.envs import AxesEnv
        >>> collector = Collector(AxesEnv(batch_size=(2,), seed=0), None,
        ...                       frames_per_batch=4, total_frames=8)
        >>> state = collector_trajectory_state(collector)
        >>> collector._carrier["position"] += 1.0  # the episodes move on ...
        >>> load_collector_trajectory_state(collector, state)  # ... and are put back
        >>> torch.equal(collector._carrier["position"], state["carrier"]["position"])
        True
        >>> collector.shutdown()
    """
    collector._carrier = state["carrier"].to(collector._carrier.device)
    collector._traj_pool.load_state_dict(state["traj_pool"])


def anneal(module, frames: int) -> None:
    """``module.step(frames)``, with ``EGreedyModule``'s per-frame loop done in one pass.

    TorchRL's ``EGreedyModule.step(n)`` runs ``n`` rounds of four tensor ops
    (``eps = max(eps_end, eps - (eps_init - eps_end) / N)``, in float32): a few
    milliseconds per collected batch. The same float32 recurrence on scalars gives the
    same epsilon bit for bit, and stops once ``eps_end`` is reached. Other modules (and
    subclasses that override ``step``) are stepped as usual.

    Examples:
        >>> from torchrl.data import OneHot
        >>> a = EGreedyModule(OneHot(4), eps_init=1.0, eps_end=0.1, annealing_num_steps=1000)
        >>> b = EGreedyModule(OneHot(4), eps_init=1.0, eps_end=0.1, annealing_num_steps=1000)
        >>> a.step(700); anneal(b, 700)
        >>> torch.equal(a.eps, b.eps), round(b.eps.item(), 4)
        (True, 0.37)
    """
    if type(module).step is not EGreedyModule.step or frames <= 0:
        module.step(frames)
        return
    # the stock expression, once: the decrement is the same float32 value every round
    delta = (module.eps_init - module.eps_end) / module.annealing_num_steps
    d = np.float32(delta.item())
    if not d > 0:  # eps_init <= eps_end (or nan): not a decay, keep the stock loop
        module.step(frames)
        return
    end = np.float32(module.eps_end.item())
    eps = np.float32(module.eps.item())
    for _ in range(frames):
        if eps <= end:  # max(end, end - d) == end from here on
            eps = end
            break
        eps = max(end, np.float32(eps - d))
    module.eps.data.fill_(float(eps))


def target_update(updater) -> None:
    """``updater.step()``, with ``SoftUpdate``'s per-network TensorDict work done in one pass.

    ``SoftUpdate.step`` lerps each target network towards its source through
    ``TensorDict.data`` views (which cost more than the lerp for small networks); the
    same ``lerp_`` on the leaf tensors gives the same targets bit for bit. The leaf lists
    are gathered once per updater (walking the TensorDicts costs ten times the lerps)
    and again when the loss's parameter objects were replaced (a cast such as
    ``loss.double()`` keeps them and swaps their ``.data``, which is read per call;
    ``load_state_dict`` and ``SoftUpdate.init_`` write in place).
    Other updaters (``HardUpdate``, subclasses) are stepped as usual.

    Examples:
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl.data import OneHot
        >>> loss = DQNLoss(QValueActor(MLP(3, 2, num_cells=[4]), in_keys=["obs"],
        ...                            spec=OneHot(2)), action_space="one_hot")
        >>> updater = SoftUpdate(loss, tau=0.5)
        >>> target_update(updater)  # the target moves half-way to the (equal) source
        >>> all(torch.equal(a, b) for a, b in zip(
        ...     loss.value_network_params.values(True, True),
        ...     loss.target_value_network_params.values(True, True)))
        True
    """
    if type(updater) is not SoftUpdate or not updater.initialized:
        updater.step()
        return
    for name in updater._target_names:  # as the stock step: touch the target properties
        getattr(updater.loss_module, name)
    first = next(updater.loss_module.parameters(), None)
    cached = updater.__dict__.get("_sosf_lerp_leaves")
    if cached is None or cached[0] is not first:
        cached = (first, *_lerp_leaves(updater))
        updater.__dict__["_sosf_lerp_leaves"] = cached
    _, targets, sources = cached
    with torch.no_grad():  # targets through .data, as the stock step; sources only read
        # CPU: one lerp_ per tensor, as the stock step; other devices: fused, same maths
        torch._foreach_lerp_([t.data for t in targets], sources, 1 - updater.eps)


def _lerp_leaves(updater) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The (target, source) leaf tensors ``SoftUpdate.step`` lerps, as two lists."""
    targets: list[torch.Tensor] = []
    sources: list[torch.Tensor] = []
    for key, source in updater._sources.items():
        target = updater._targets.get(f"target_{key}")
        if target.requires_grad:
            raise RuntimeError("the target parameter is part of a graph.")
        if isinstance(source, TensorDictBase):
            targets += target.values(True, True)
            sources += source.values(True, True)
        else:
            targets.append(target)
            sources.append(source)
    return targets, sources


class ArgmaxQValueModule(QValueModule):
    """TorchRL's ``QValueModule`` whose one-hot action is that of ``argmax``.

    ``QValueModule`` builds its one-hot action with the private static method
    ``_one_hot`` (``value == value.max()``: several ones on a tie) and, for one-hot
    actions, reads ``chosen_action_value`` with ``_default_action_value``
    (``(action * values).sum()``). Both are overridden here: the one-hot of
    ``argmax`` (the first maximal action, as for ``"categorical"``) and a gather at it
    (exact, and finite beside masked values). The public class built on it is
    :class:`~torchrl_sosf.modules.GreedyQValueModule`.

    Examples:
        >>> tie = torch.tensor([[1.0, 3.0, 3.0]])
        >>> action, value, chosen = ArgmaxQValueModule("one-hot")(tie)
        >>> action.tolist(), chosen.tolist()
        ([[0, 1, 0]], [[3.0]])
    """

    @staticmethod
    def _one_hot(value: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.one_hot(value.argmax(-1), value.shape[-1])

    @staticmethod
    def _default_action_value(values: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        # a gather, not (action * values).sum(): exact, and finite next to masked values
        return values.gather(-1, action.argmax(-1, keepdim=True))


def native_frame_skip(cls: _EnvType) -> _EnvType:
    """Class decorator: ``cls`` repeats its action ``frame_skip`` times in its own ``_step``.

    Sets ``EnvBase._has_frame_skip``: without it, EnvBase's metaclass wraps an instance
    whose ``__dict__`` holds ``frame_skip > 1`` in a ``FrameSkipTransform`` (the action
    would then be repeated twice over). Subclasses inherit it.

    Examples:
        >>> @native_frame_skip
        ... class Repeating(EnvBase):
        ...     pass
        >>> Repeating._has_frame_skip, EnvBase._has_frame_skip
        (True, False)
    """
    cls._has_frame_skip = True  # type: ignore[attr-defined]
    return cls


def missing_tolerance(transform, mode: bool = True) -> AbstractContextManager:
    """A context in which ``transform`` tolerates (``mode=True``) absent input keys.

    TorchRL's ``_set_missing_tolerance``: sets ``transform.set_missing_tolerance(mode)``
    on entry and puts the previous mode back on exit. A transform's ``_reset`` runs its
    ``_call`` inside it, as TorchRL's own observation transforms do, so a reset output
    without the transform's keys passes through.

    Examples:
        >>> from torchrl.envs.transforms import ObservationNorm
        >>> t = ObservationNorm(loc=0.0, scale=1.0, in_keys=["x"])
        >>> with missing_tolerance(t):
        ...     inside = t.missing_tolerance
        >>> inside, t.missing_tolerance
        (True, False)
    """
    return _set_missing_tolerance(transform, mode)


def inner_step(env: EnvBase) -> Callable[[TensorDictBase], TensorDictBase]:
    """``env._step``: the env's own transition, without ``EnvBase.step``'s work around it.

    ``EnvBase.step(td)`` calls ``_step(td)`` and then post-processes its output (reward
    and done shapes, type checks) and nests it under ``"next"``; an env that wraps
    another one and is itself an ``EnvBase`` calls the inner ``_step``, so the
    post-processing runs once, in its own ``step``. Returns the bound method (its
    ``__name__`` is ``"_step"``).

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = AxesEnv(batch_size=(2,), seed=0)
        >>> td = env.rand_action(env.reset())
        >>> out = inner_step(env)(td)
        >>> inner_step(env).__name__, "next" in out.keys(), out.batch_size
        ('_step', False, torch.Size([2]))
    """
    return env._step


def bilinear_aa_resize_into(src: torch.Tensor, size: list[int], out: torch.Tensor) -> None:
    """``F.interpolate(src, size, mode="bilinear", antialias=True)``, written into ``out``.

    ``torch.ops.aten._upsample_bilinear2d_aa.out`` (``align_corners=False``, no scale
    factors): the kernel ``F.interpolate`` dispatches to, without its argument handling and
    output allocation. ``src`` is ``(N, C, H, W)`` (a channels-last view of ``uint8``
    frames is the fast CPU case); ``out`` is ``(N, C, *size)`` of ``src``'s dtype.

    Examples:
        >>> import torch.nn.functional as F
        >>> src = torch.randint(0, 256, (1, 6, 8, 3), dtype=torch.uint8).permute(0, 3, 1, 2)
        >>> out = torch.empty(1, 3, 3, 4, dtype=torch.uint8)
        >>> bilinear_aa_resize_into(src, [3, 4], out)
        >>> torch.equal(out, F.interpolate(src, size=(3, 4), mode="bilinear", antialias=True))
        True
    """
    torch.ops.aten._upsample_bilinear2d_aa.out(src, size, False, None, None, out=out)


def tensor_storage_data(storage) -> Any:
    """An initialized ``TensorStorage``'s data at full capacity (``storage._storage``).

    ``storage[:]`` gives the filled rows only; this is the preallocated whole (a
    TensorDict of ``max_size`` rows for TensorDict data).

    Examples:
        >>> from torchrl.data import LazyTensorStorage
        >>> storage = LazyTensorStorage(10)
        >>> storage.set(range(3), TensorDict({"x": torch.ones(3, 2)}, [3]))
        >>> tensor_storage_data(storage).shape, len(storage)
        (torch.Size([10]), 3)
    """
    return storage._storage


@contextmanager
def tensor_storage_rows(storage, rows: int) -> Iterator[None]:
    """A context in which ``storage``'s data is its first ``rows`` rows (a view).

    Swaps ``storage._storage`` for ``storage._storage[:rows]`` and puts the full data back
    on exit, also on an error: a ``dumps`` inside writes those rows only, a ``loads``
    inside reads them into the full-capacity data.

    Examples:
        >>> from torchrl.data import LazyTensorStorage
        >>> storage = LazyTensorStorage(10)
        >>> storage.set(range(3), TensorDict({"x": torch.ones(3, 2)}, [3]))
        >>> with tensor_storage_rows(storage, 3):
        ...     inside = tensor_storage_data(storage).shape
        >>> inside, tensor_storage_data(storage).shape
        (torch.Size([3]), torch.Size([10]))
    """
    full = storage._storage
    storage._storage = full[:rows]
    try:
        yield
    finally:
        storage._storage = full


def tensor_storage_init(storage, row) -> None:
    """Allocates an uninitialized ``TensorStorage`` at full capacity for rows like ``row``.

    ``storage._init(row)``, which the storage's first ``set`` otherwise calls: the data
    is then ``max_size`` rows shaped as ``row`` (their values unset).

    Examples:
        >>> from torchrl.data import LazyTensorStorage
        >>> storage = LazyTensorStorage(10)
        >>> tensor_storage_init(storage, TensorDict({"x": torch.zeros(2)}, []))
        >>> storage.initialized, tensor_storage_data(storage)["x"].shape
        (True, torch.Size([10, 2]))
    """
    storage._init(row)


def reduce_loss(
    loss: LossModule,
    per_sample: torch.Tensor,
    tensordict: TensorDictBase,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """``loss._reduce_loss``: TorchRL's reduction of per-sample losses.

    ``loss.reduction`` (``"mean"`` / ``"sum"`` / ``"none"``), importance ``weights`` (a
    weighted mean ``sum(w * l) / sum(w)``) and the loss masks of ``tensordict``, as in
    TorchRL's own losses.

    Examples:
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl.modules import QValueActor
        >>> loss = DQNLoss(QValueActor(torch.nn.Linear(3, 2), action_space="one-hot"), action_space="one-hot")
        >>> td = TensorDict({}, [4])
        >>> x = torch.tensor([1.0, 2.0, 3.0, 4.0])
        >>> reduce_loss(loss, x, td).item(), reduce_loss(loss, x, td, torch.tensor([1., 0, 0, 1])).item()
        (2.5, 2.5)
    """
    return loss._reduce_loss(per_sample, tensordict, weights=weights)


def priority_weight(loss: LossModule, tensordict: TensorDictBase) -> torch.Tensor | None:
    """``loss._maybe_get_priority_weight``: the importance weights a prioritised sampler
    wrote at the loss's ``priority_weight`` key (``None`` when absent or switched off).

    Examples:
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl.modules import QValueActor
        >>> loss = DQNLoss(QValueActor(torch.nn.Linear(3, 2), action_space="one-hot"), action_space="one-hot")
        >>> priority_weight(loss, TensorDict({}, [2])) is None
        True
        >>> priority_weight(loss, TensorDict({"priority_weight": torch.ones(2)}, [2])).tolist()
        [1.0, 1.0]
    """
    return loss._maybe_get_priority_weight(tensordict)


def metaworld_fix_task(env: Any, rand_vec: np.ndarray) -> None:
    """Fixes a Metaworld env's task without its benchmark objects: the object and goal
    positions ``rand_vec`` (``_last_rand_vec``, frozen: every reset keeps them), the task
    marked set (``_set_task_called``: reset refuses to run otherwise) and the goal in the
    observation (``_partially_observable = False``).

    Examples:
        >>> from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3
        >>> env = SawyerReachEnvV3()
        >>> metaworld_fix_task(env, np.array([0.0, 0.6, 0.02, 0.1, 0.8, 0.2]))
        >>> env.reset()[0][-3:].round(2).tolist()  # the goal, observed
        [0.1, 0.8, 0.2]
        >>> env.close()
    """
    env._last_rand_vec = rand_vec
    env._freeze_rand_vec = True
    env._set_task_called = True
    env._partially_observable = False


def metaworld_set_goal(env: Any, goal: np.ndarray) -> None:
    """Moves a Metaworld env's goal to ``goal`` (``_target_pos``) and refreshes the
    previous observation its next step stacks (``_prev_obs``), as its own reset does.

    Examples:
        >>> from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3
        >>> env = SawyerReachEnvV3()
        >>> metaworld_fix_task(env, np.array([0.0, 0.6, 0.02, 0.1, 0.8, 0.2]))
        >>> _ = env.reset()
        >>> metaworld_set_goal(env, np.array([-0.1, 0.7, 0.25]))
        >>> env._get_obs()[-3:].round(2).tolist()
        [-0.1, 0.7, 0.25]
        >>> env.close()
    """
    env._target_pos = goal
    env._prev_obs = env._get_curr_obs_combined_no_goal()
