"""``FrameOnceReplayBuffer``: a pixel replay buffer that stores each frame once.

A transition of a frame-stacking env (Doom: 4 RGB frames, ``uint8 (12, 84, 84)``) holds
two stacks, ``s`` and ``s'``, that share 3 of their 4 frames, and ``s'`` of one step is
``s`` of the next: stored as collected, every frame is kept 8 times. This buffer keeps
one frame per transition (plus the first frame of each episode) and rebuilds the
stacks when it is sampled, bit for bit.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage
from torchrl.envs.transforms import Transform

from torchrl_sosf._compat import tensor_storage_data
from torchrl_sosf._validation import check_int, is_int

__all__ = ["FrameOnceReplayBuffer", "bytes_per_transition", "replay_nbytes"]

FRAME_SLACK = 1.125
"""Frames the buffer first allocates per transition of capacity (episode starts add
one frame each; the store grows by a quarter when they need more)."""

_TAIL_AGE = 8  # extends a trajectory's last s' waits for its continuation (if still stored)


def _ids_key(key: NestedKey) -> NestedKey:
    """Where the frame ids of the stack ``key`` are stored: ``("next", "pixels")`` ->
    ``("next", "pixels_frame_ids")``."""
    key = unravel_key(key)
    if isinstance(key, str):
        return f"{key}_frame_ids"
    return (*key[:-1], f"{key[-1]}_frame_ids")


def _crc(stack: torch.Tensor) -> int:
    return zlib.crc32(stack.detach().contiguous().cpu().numpy().data)


class _FrameStore:
    """A ring of frames addressed by a frame id that only grows (``slot = id % capacity``).

    The frames in ``[live_from, next_id)`` are kept; a write that would overwrite one of
    them grows the ring first (by a quarter, at least to what it needs).
    """

    def __init__(self, capacity_hint: int):
        self.capacity_hint = capacity_hint
        self.frames: torch.Tensor | None = None
        self.next_id = 0

    @property
    def capacity(self) -> int:
        return 0 if self.frames is None else self.frames.shape[0]

    @property
    def nbytes(self) -> int:
        return 0 if self.frames is None else self.frames.numel() * self.frames.element_size()

    def write(self, frames: torch.Tensor, live_from: int, device) -> None:
        k = frames.shape[0]
        if self.frames is None:
            size = max(self.capacity_hint, 2 * k)
            self.frames = torch.empty((size, *frames.shape[1:]), dtype=frames.dtype, device=device)
        elif frames.shape[1:] != self.frames.shape[1:] or frames.dtype != self.frames.dtype:
            raise ValueError(
                f"FrameOnceReplayBuffer: frames of shape {tuple(frames.shape[1:])} and dtype "
                f"{frames.dtype} cannot join a buffer of {tuple(self.frames.shape[1:])} "
                f"{self.frames.dtype} frames (one env per buffer; empty() it first)"
            )
        need = self.next_id + k - live_from
        if need > self.capacity:
            self._grow(max(need, math.ceil(self.capacity * 1.25)), live_from)
        slots = torch.arange(self.next_id, self.next_id + k, device=self.frames.device)
        self.frames[slots % self.capacity] = frames.to(self.frames.device)
        self.next_id += k

    def _grow(self, capacity: int, live_from: int) -> None:
        old = self.frames
        new = torch.empty((capacity, *old.shape[1:]), dtype=old.dtype, device=old.device)
        ids = torch.arange(live_from, self.next_id, device=old.device)
        new[ids % capacity] = old[ids % old.shape[0]]
        self.frames = new

    def get(self, ids: torch.Tensor) -> torch.Tensor:
        return self.frames[ids.to(self.frames.device) % self.capacity]

    def live(self, live_from: int) -> torch.Tensor:
        """The frames ``live_from .. next_id - 1``, in id order."""
        return self.get(torch.arange(live_from, self.next_id))

    def restore(self, frames: torch.Tensor, first_id: int, next_id: int, capacity: int, device):
        self.frames = torch.empty((capacity, *frames.shape[1:]), dtype=frames.dtype, device=device)
        self.next_id = next_id
        if frames.shape[0]:
            ids = torch.arange(first_id, next_id, device=device)
            self.frames[ids % capacity] = frames.to(device)

    def clear(self) -> None:
        self.frames, self.next_id = None, 0


class _RebuildStacks(Transform):
    """Sample-time half of :class:`FrameOnceReplayBuffer`: frame ids -> pixel stacks."""

    def __init__(self, store: _FrameStore, keys: list[NestedKey]):
        super().__init__(in_keys=[], out_keys=[])
        self.__dict__["_store"] = store  # a plain object, not a submodule or a state
        self.stack_keys = keys

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # a new TensorDict: buffer[:] of a full storage hands over the storage's own
        out = tensordict.exclude(*(_ids_key(k) for k in self.stack_keys))
        for key in self.stack_keys:
            ids = tensordict.get(_ids_key(key), None)
            if ids is None:
                continue
            frames = self._store.get(ids.reshape(-1))  # [n * F, c, h, w], oldest first
            stack = frames.reshape(*ids.shape[:-1], -1, *frames.shape[-2:])
            out.set(key, stack.to(ids.device))
        return out

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(keys={self.stack_keys})"


class FrameOnceReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` of frame-stacked pixels that
    stores each frame once and rebuilds the stacks of ``s``, ``s'`` (and of the n-step
    ``s_{t+k}``) when it is sampled, bit for bit.

    The transitions (everything but the stacks, plus 4 frame ids per stack) live in
    ``storage``, a TorchRL :class:`~torchrl.data.TensorStorage`, written and sampled by
    TorchRL's writer and the ``sampler`` given (uniform, or e.g.
    :class:`~torchrl_sosf.data.RareEventSampler`, which reads the stored flags): a
    transition has the index it would have in a ``TensorDictReplayBuffer`` over the same
    storage, so the same sampler draws give the same batch. The frames live in a ring
    beside it; per transition it holds the newest frame of ``s'``, and per episode its
    first frame (the env pads the first stack with it).

    How a stack becomes frame ids (``extend``; batches ``[*B]`` are flattened as
    ``data.reshape(-1)``, so a collector's ``[envs, time]`` batch gives each env's steps
    in a row): a transition's ``s`` that equals the ``s'`` of the one before it (or of
    the last step of a trajectory in an earlier batch, found by a checksum) takes its
    ids; ``s'`` whose first 3 frames are the last 3 of ``s`` adds one frame; anything
    else (an episode's first stack: its frames are stored once each, repeats shared).
    Frames are shared only where their bytes are equal, so the stacks of different
    games are never mixed and a sampled stack is always the stored one, whatever the
    env, the collector (its batches, dropped transitions, resets) or the order of the
    extends. Entries of ``shifted_keys`` (the n-step ``s_{t+k}`` of
    :class:`~torchrl_sosf.data.NStepReturns`) hold ``s'`` of a later transition: the
    ids of ``("next", pixels_key)`` of transition ``t + steps - 1``, checked likewise.

    Why not TorchRL's own pieces (0.14): ``CatFrames.make_rb_transform_and_sampler``
    samples ``SliceSampler`` slices (another distribution, no ``RareEventSampler``, no
    transition within the first 3 steps of an episode with ``strict_length``; the env
    lanes of a flattened ``[envs, time]`` batch are no trajectories) and stores the root
    and the ``"next"`` frame of each step (2 frames per transition); the ``Sequence``
    sample unit clamps its burn-in at the write seam (the oldest transitions' stacks
    would be padded, not exact), needs a time-major ``[time, envs]`` storage, and one
    frame per stored step cannot hold both an episode's first and its terminal frame.

    Args:
        storage (TensorStorage): the transitions' storage, one-dimensional (e.g.
            :class:`~torchrl.data.LazyTensorStorage` ``(size)``); the frame ring is put
            on its device.

    Keyword Args:
        pixels_key (NestedKey): the stacked pixels at the root; their ``"next"``
            counterpart is ``("next", pixels_key)``. Defaults to ``"pixels"``.
        next_key (NestedKey, optional): the one-step ``s'`` stack, if not
            ``("next", pixels_key)`` (e.g. when ``("next", pixels_key)`` is a
            ``MultiStep`` target, then one of ``shifted_keys``).
        frame_stack (int): frames per stack, stacked along dim ``-3``, oldest first.
            Defaults to 4.
        shifted_keys (mapping of NestedKey to NestedKey, optional): stacks that are the
            one-step ``s'`` of a later transition, each with its ``steps`` entry
            (``k``): ``{("n_step", "pixels"): ("n_step", "steps")}`` for
            ``NStepReturns``. A stack with a window dimension before it (``[n, *stack]``)
            holds ``s'`` of ``t + min(j, k - 1)`` at window position ``j``.
        frame_capacity (int, optional): frames allocated at the first extend. Defaults
            to ``FRAME_SLACK = 1.125`` per transition of ``storage``; the ring grows by a
            quarter when the live frames need more.
        **kwargs: the other :class:`~torchrl.data.TensorDictReplayBuffer` arguments
            (``sampler``, ``batch_size``, ``transform``: run on the rebuilt stacks,
            e.g. :class:`~torchrl_sosf.modules.PixelReplayTransform`, ...).

    Examples:
        Three frames of one game, stacked 2 at a time (a first stack repeats the
        first frame, as CatFrames and the Doom envs pad it):

        >>> import logging
        >>> logging.getLogger("torchrl").setLevel(logging.WARNING)  # no storage INFO lines
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> f = torch.arange(4, dtype=torch.uint8).view(4, 1, 1, 1).expand(4, 1, 2, 2)
        >>> data = TensorDict({
        ...     "pixels": torch.stack([torch.cat([f[0], f[0]]), torch.cat([f[0], f[1]]),
        ...                            torch.cat([f[1], f[2]])]),
        ...     ("next", "pixels"): torch.stack([torch.cat([f[0], f[1]]),
        ...                                      torch.cat([f[1], f[2]]),
        ...                                      torch.cat([f[2], f[3]])]),
        ...     ("next", "reward"): torch.ones(3, 1),
        ... }, [3])
        >>> buffer = FrameOnceReplayBuffer(
        ...     storage=LazyTensorStorage(10), frame_stack=2, batch_size=3
        ... )
        >>> _ = buffer.extend(data)
        >>> buffer.frames_stored  # f0 .. f3, each once (6 stacks of 2 frames)
        4
        >>> (buffer[:].exclude("index") == data).all()  # the stacks, rebuilt
        True
        >>> sorted(map(str, buffer.storage[:].keys(True, True)))  # what a transition holds
        ["('next', 'pixels_frame_ids')", "('next', 'reward')", 'index', 'pixels_frame_ids']
    """

    def __init__(
        self,
        *,
        storage: TensorStorage,
        pixels_key: NestedKey = "pixels",
        next_key: NestedKey | None = None,
        frame_stack: int = 4,
        shifted_keys: Mapping[NestedKey, NestedKey] | None = None,
        frame_capacity: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not isinstance(storage, TensorStorage) or storage.ndim != 1:
            raise TypeError(
                "FrameOnceReplayBuffer: storage must be a one-dimensional TensorStorage "
                f"(e.g. LazyTensorStorage(size)), got {type(storage).__name__}"
                + (f" with ndim={storage.ndim}" if isinstance(storage, TensorStorage) else "")
            )
        frame_stack = check_int("frame_stack", frame_stack, 1)
        if frame_capacity is not None and not (is_int(frame_capacity) and frame_capacity >= 1):
            raise ValueError(
                f"frame_capacity must be an integer >= 1 or None, got {frame_capacity!r}"
            )
        super().__init__(storage=storage, **kwargs)
        self.pixels_key = unravel_key(pixels_key)
        self.next_key = unravel_key(("next", pixels_key) if next_key is None else next_key)
        self.frame_stack = frame_stack
        self.shifted_keys = {
            unravel_key(k): unravel_key(v) for k, v in (shifted_keys or {}).items()
        }
        for key in self.shifted_keys:
            if key in (self.pixels_key, self.next_key):
                raise ValueError(
                    f"shifted_keys: {key!r} is the buffer's pixels_key or next_key; name the "
                    "stacks of later transitions only"
                )
        self.stack_keys = [self.pixels_key, self.next_key, *self.shifted_keys]
        if frame_capacity is None:
            frame_capacity = math.ceil(FRAME_SLACK * storage.max_size)
        self._store = _FrameStore(frame_capacity)
        # the last s' of each trajectory of recent extends, for the next batch's first
        # step: checksum -> [frame ids, extends since]
        self._tails: dict[int, list] = {}
        self.insert_transform(0, _RebuildStacks(self._store, self.stack_keys))

    # -- what is stored -------------------------------------------------------------------
    @property
    def frames_stored(self) -> int:
        """The frames kept: from the oldest one a stored transition refers to, to the newest."""
        return self._store.next_id - self._live_from()

    @property
    def frames_nbytes(self) -> int:
        """Bytes of the frame ring as allocated (its capacity, not only the live frames)."""
        return self._store.nbytes

    def _live_from(self) -> int:
        """The oldest frame id a stored transition refers to."""
        low = self._store.next_id
        storage = self.storage
        if storage.initialized and len(storage):
            stored = storage[:]
            for key in self.stack_keys:
                ids = stored.get(_ids_key(key), None)
                if ids is not None and ids.numel():
                    low = min(low, int(ids.min()))
        return low

    # -- extend: stacks -> frame ids --------------------------------------------------------
    def extend(self, tensordicts: TensorDictBase, *, update_priority: bool | None = None):
        if not isinstance(tensordicts, TensorDictBase):
            raise TypeError(
                f"FrameOnceReplayBuffer.extend takes a TensorDict, got {type(tensordicts).__name__}"
            )
        if tensordicts.batch_dims != 1:
            tensordicts = tensordicts.reshape(-1)
        encoded = self._encode(tensordicts)
        return super().extend(encoded, update_priority=update_priority)

    def _stacks(self, data: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = data.get(key, None)
        if value is None:
            raise KeyError(
                f"FrameOnceReplayBuffer: the transitions have no {key!r} entry (they hold "
                f"{sorted(map(str, data.keys(True, True)))}); set pixels_key / next_key / "
                "shifted_keys to the stacked pixel entries"
            )
        channels = value.shape[-3] if value.ndim >= 4 else None
        if channels is None or channels % self.frame_stack:
            raise ValueError(
                f"FrameOnceReplayBuffer: {key!r} must be [n, C, H, W] stacks of frame_stack="
                f"{self.frame_stack} frames along dim -3 (C a multiple of it), got shape "
                f"{tuple(value.shape)}"
            )
        return value

    def _encode(self, data: TensorDictBase) -> TensorDictBase:
        n, F = data.shape[0], self.frame_stack
        S = self._stacks(data, self.pixels_key)
        N = self._stacks(data, self.next_key)
        if S.shape != N.shape or S.dtype != N.dtype:
            raise ValueError(
                f"FrameOnceReplayBuffer: {self.pixels_key!r} {tuple(S.shape)} {S.dtype} and "
                f"{self.next_key!r} {tuple(N.shape)} {N.dtype} must have the same shape and dtype"
            )
        frame = (S.shape[-3] // F, *S.shape[-2:])
        Sf, Nf = S.reshape(n, F, *frame), N.reshape(n, F, *frame)
        size = math.prod(frame)
        S2, N2 = S.reshape(n, F * size), N.reshape(n, F * size)
        # s_t == s'_{t-1}: the step continues the one before it in the batch
        cont = torch.zeros(n, dtype=torch.bool, device=S.device)
        if n > 1:
            cont[1:] = (S2[1:] == N2[:-1]).all(-1)
        # s' = s shifted by one frame, plus a new one
        shifted = (N2[:, : (F - 1) * size] == S2[:, size:]).all(-1)
        cont_l, shifted_l = cont.tolist(), shifted.tolist()

        base = self._store.next_id
        pending: list[torch.Tensor] = []

        def new_frame(x: torch.Tensor) -> int:
            pending.append(x)
            return base + len(pending) - 1

        def new_stack(stack: torch.Tensor) -> list[int]:  # [F, *frame]; repeats share an id
            same = (stack[1:] == stack[:-1]).flatten(1).all(-1).tolist()
            ids = [new_frame(stack[0])]
            for j in range(1, F):
                ids.append(ids[-1] if same[j - 1] else new_frame(stack[j]))
            return ids

        # the trajectories left off: the recent ones whose frames are all still stored
        live = self._live_from()
        self._tails = {
            k: [ids, age + 1]
            for k, (ids, age) in self._tails.items()
            if age < _TAIL_AGE and min(ids) >= live
        }
        s_ids: list[list[int]] = []
        n_ids: list[list[int]] = []
        for i in range(n):
            if cont_l[i]:
                sid = n_ids[-1]
            else:  # a trajectory that an earlier extend left off, or a new one
                sid = self._find_tail(Sf[i]) or new_stack(Sf[i])
            nid = sid[1:] + [new_frame(Nf[i, F - 1])] if shifted_l[i] else new_stack(Nf[i])
            s_ids.append(sid)
            n_ids.append(nid)
        for i in range(n):  # the last s' of each trajectory: the next batch may go on from it
            if i == n - 1 or not cont_l[i + 1]:
                self._tails[_crc(Nf[i])] = [n_ids[i], 0]

        device = S.device
        ids = {  # (reshaped: an empty batch, e.g. all of it dropped, gives [0, F])
            self.pixels_key: torch.tensor(s_ids, dtype=torch.int64, device=device).view(n, F),
            self.next_key: torch.tensor(n_ids, dtype=torch.int64, device=device).view(n, F),
        }
        for key, steps_key in self.shifted_keys.items():
            ids[key] = self._encode_shifted(data, key, steps_key, N2, n_ids, new_stack)
        if pending:
            self._store.write(torch.stack(pending), live, self._device(device))
        out = data.exclude(*self.stack_keys)
        for key, value in ids.items():
            out.set(_ids_key(key), value)
        return out

    def _encode_shifted(self, data, key, steps_key, N2, n_ids, new_stack) -> torch.Tensor:
        n, F = N2.shape[0], self.frame_stack
        value = self._stacks(data, key)
        window = value.ndim == 5  # [n, W, C, H, W']
        V = value if window else value.unsqueeze(1)
        steps = data.get(steps_key, None)
        if steps is None:
            raise KeyError(
                f"FrameOnceReplayBuffer: shifted_keys[{key!r}] names the steps entry "
                f"{steps_key!r}, which the transitions lack"
            )
        W = V.shape[1]
        k = steps.reshape(n, 1) if steps.ndim == 1 else steps.flatten(1)
        k = k[:, 0].long()  # [n]
        if window:  # position j: s' of t + min(j, k - 1)
            offsets = torch.minimum(torch.arange(W, device=k.device)[None], (k - 1)[:, None])
        else:  # s' of t + k - 1
            offsets = (k - 1)[:, None]
        target = torch.arange(n, device=k.device)[:, None] + offsets
        valid = (target >= 0) & (target < n)
        target = target.clamp(0, n - 1)
        same = (V.reshape(n, W, N2.shape[1]) == N2.to(V.device)[target.to(V.device)]).all(-1)
        same = (same & valid.to(same.device)).tolist()
        target_l = target.tolist()
        frames = V.reshape(n, W, F, V.shape[-3] // F, *V.shape[-2:])
        out = [
            [n_ids[target_l[i][j]] if same[i][j] else new_stack(frames[i, j]) for j in range(W)]
            for i in range(n)
        ]
        result = torch.tensor(out, dtype=torch.int64, device=value.device).view(n, W, F)
        return result if window else result[:, 0]

    def _find_tail(self, stack: torch.Tensor) -> list[int] | None:
        found = self._tails.get(_crc(stack))
        if found is None:
            return None
        ids = torch.tensor(found[0])
        stored = self._store.get(ids).to(stack.device)
        return list(found[0]) if torch.equal(stored, stack) else None

    def _device(self, default):
        device = getattr(self.storage, "device", None)
        if device is None or str(device) == "auto":
            return default
        return torch.device(device)

    # -- empty, save and load ---------------------------------------------------------------
    def empty(self, empty_write_count: bool = True):
        super().empty(empty_write_count=empty_write_count)
        self._store.clear()
        self._tails = {}

    def _frame_state(self) -> tuple[torch.Tensor, dict]:
        first = self._live_from()
        meta = {
            "first_id": first,
            "next_id": self._store.next_id,
            "capacity": self._store.capacity,
            "tails": [[key, ids, age] for key, (ids, age) in self._tails.items()],
        }
        if self._store.frames is None:
            return torch.zeros(0, dtype=torch.uint8), meta
        return self._store.live(first).cpu(), meta

    def _restore_frames(self, frames: torch.Tensor, meta: dict) -> None:
        self._tails = {int(key): [list(ids), age] for key, ids, age in meta["tails"]}
        if meta["capacity"] == 0:
            self._store.clear()
            return
        device = self._device(torch.device("cpu"))
        self._store.restore(
            frames, meta["first_id"], meta["next_id"], meta["capacity"], device=device
        )

    def dumps(self, path) -> None:
        """``TensorDictReplayBuffer.dumps`` (the transitions, sampler, writer), then the
        live frames (``frames/``, a memory-mapped TensorDict) and ``frame_once.json``."""
        super().dumps(path)
        path = Path(path).absolute()
        frames, meta = self._frame_state()
        if frames.shape[0]:
            TensorDict({"frames": frames}, [frames.shape[0]]).memmap(path / "frames")
        (path / "frame_once.json").write_text(json.dumps(meta))

    def loads(self, path) -> None:
        super().loads(path)
        path = Path(path).absolute()
        meta_file = path / "frame_once.json"
        if not meta_file.is_file():
            raise FileNotFoundError(
                f"FrameOnceReplayBuffer.loads: {meta_file} is missing: {path} was not written "
                "by a FrameOnceReplayBuffer (buffer.frame_once must match the saved run's)"
            )
        meta = json.loads(meta_file.read_text())
        if (path / "frames").exists():
            frames = TensorDict.load_memmap(path / "frames")["frames"].clone()
        else:
            frames = torch.zeros(0, dtype=torch.uint8)
        self._restore_frames(frames, meta)

    def state_dict(self) -> dict[str, Any]:
        frames, meta = self._frame_state()
        return {**super().state_dict(), "_frames": {"frames": frames, "meta": meta}}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        state = dict(state_dict)
        saved = state.pop("_frames")
        super().load_state_dict(state)
        self._restore_frames(saved["frames"], saved["meta"])


def replay_nbytes(buffer: TensorDictReplayBuffer) -> int:
    """Bytes a replay buffer holds as allocated: its ``TensorStorage`` at full capacity
    plus, for a :class:`FrameOnceReplayBuffer`, its frame ring.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = buffer.extend(TensorDict({"x": torch.zeros(10, 3)}, [10]))
        >>> replay_nbytes(buffer)  # 100 x (3 floats + the int64 "index")
        2000
    """
    storage = buffer.storage
    total = 0
    if storage.initialized:
        data = tensor_storage_data(storage)
        total = sum(v.numel() * v.element_size() for v in data.values(True, True))
    return total + (buffer.frames_nbytes if isinstance(buffer, FrameOnceReplayBuffer) else 0)


def bytes_per_transition(
    example: TensorDictBase,
    *,
    pixels_key: NestedKey = "pixels",
    frame_stack: int = 4,
    shifted_keys: tuple[NestedKey, ...] = (),
    frame_once: bool = True,
) -> int:
    """Bytes per stored transition of ``example`` (one transition, or a batch of them):
    as a ``TensorDictReplayBuffer`` stores it (``frame_once=False``: every entry, the
    stacks of ``s`` and ``s'`` included), or as a :class:`FrameOnceReplayBuffer` does
    (the entries but the stacks, 4 int64 frame ids per stack and ``FRAME_SLACK`` frames).

    Examples:
        >>> from tensordict import TensorDict
        >>> t = TensorDict({"pixels": torch.zeros(12, 84, 84, dtype=torch.uint8),
        ...                 ("next", "pixels"): torch.zeros(12, 84, 84, dtype=torch.uint8),
        ...                 ("next", "reward"): torch.zeros(1)}, [])
        >>> bytes_per_transition(t, frame_once=False)  # two stacks of 4 RGB frames
        169348
        >>> bytes_per_transition(t)  # 1.125 frames of 21,168 bytes, 8 ids, the reward
        23882
    """
    count = max(example.numel(), 1)
    entries = {k: v.numel() * v.element_size() // count for k, v in example.items(True, True)}
    if not frame_once:
        return int(sum(entries.values()))
    stacks = [unravel_key(pixels_key), unravel_key(("next", pixels_key))]
    stacks += [unravel_key(k) for k in shifted_keys]
    pixels = example.get(stacks[0])
    frame_bytes = pixels.numel() * pixels.element_size() // count // frame_stack
    rest = sum(v for k, v in entries.items() if unravel_key(k) not in stacks)
    # frame_stack int64 ids per stack (a windowed one holds several; a missing one, one)
    ids = sum(8 * frame_stack * max(entries.get(k, 0) // entries[stacks[0]], 1) for k in stacks)
    return int(rest + ids + math.ceil(FRAME_SLACK * frame_bytes))
