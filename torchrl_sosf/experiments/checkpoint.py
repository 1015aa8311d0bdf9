"""Atomic run checkpoints: a state file plus the replay buffer's TorchRL storage dump.

A run's folder holds ``checkpoint.pt`` (model, loss with its target parameters,
optimisers, exploration, counters, RNG states, ...) and one ``replay_buffer-<frames>-<ns>``
folder written by ``ReplayBuffer.dumps`` (none with ``checkpoint_buffer=false``: the state
file names no folder then). ``checkpoint.pt`` names the buffer folder it goes with and is
the commit point:

1. the buffer is dumped into ``.replay_buffer-<frames>-<ns>.tmp``, fsynced, renamed;
2. ``checkpoint.pt`` is written to ``checkpoint.pt.tmp``, fsynced and ``os.replace``-d;
3. only then are older buffer folders deleted.

A ``SIGKILL`` at any instant therefore leaves either the previous pair or the new pair
complete on disk, never a state file pointing at a half-written buffer.

Only the filled part of a ``LazyTensorStorage`` is written (a 100k-transition buffer
holding 2,048 transitions takes 2,048 rows on disk, not 100k), and the free disk space is
checked first: a checkpoint that would not fit raises :class:`DiskSpaceError` and leaves
the previous pair as it was. A file that is not a readable checkpoint raises
:class:`CheckpointError` naming it.

:class:`RunCheckpoint` names every part of a run once (model, loss, optimisers,
exploration, target updater, run state, collector, RNG, buffer): what it saves and what
it restores follow from that one call.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import time
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import is_tensor_collection
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_sosf._compat import tensor_storage_data, tensor_storage_init, tensor_storage_rows

__all__ = [
    "CheckpointError",
    "DiskSpaceError",
    "RunCheckpoint",
    "save_checkpoint",
    "load_checkpoint",
    "save_run_checkpoint",
    "load_run_checkpoint",
]

CHECKPOINT = "checkpoint.pt"
_BUFFER_PREFIX = "replay_buffer-"


class CheckpointError(ValueError):
    """A file that is not a readable torchrl-sosf checkpoint; the message names it.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> _ = path.write_bytes(b"not a checkpoint")
        >>> try:
        ...     load_checkpoint(path)
        ... except CheckpointError as err:
        ...     print(str(err).startswith(f"transfer.checkpoint: {str(path)!r} is not a readable"))
        True
    """


class DiskSpaceError(OSError):
    """Too little free disk space for the next checkpoint; the previous one is intact.

    Examples:
        >>> str(DiskSpaceError("checkpoint: not enough free disk space in runs/a"))
        'checkpoint: not enough free disk space in runs/a'
    """


# torch.load's errors on a file that is cut short, overwritten or not a torch file
_UNREADABLE = (
    pickle.UnpicklingError,
    EOFError,
    RuntimeError,
    zipfile.BadZipFile,
    OSError,
    ImportError,  # a pickle of classes this install does not have
    AttributeError,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
)


def _read(path: Path, field: str) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except _UNREADABLE as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"{field}: {str(path)!r} is not a readable checkpoint (truncated, or not a "
            f"torch file: {first})"
        ) from None


def _nbytes(obj: Any) -> int:
    """Bytes of the tensors in a nested state (what ``torch.save`` will write, about)."""
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, Mapping):
        return sum(_nbytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_nbytes(v) for v in obj)
    return 0


def _filled_storage(buffer) -> Any:
    """The buffer's ``TensorStorage`` when only a prefix of it is filled (else ``None``)."""
    storage = getattr(buffer, "storage", None)
    if (
        isinstance(storage, TensorStorage)
        and storage.initialized
        and is_tensor_collection(tensor_storage_data(storage))
        and len(storage) < storage.max_size
        and storage.ndim == 1
    ):
        return storage
    return None


def _buffer_nbytes(buffer) -> int:
    storage = getattr(buffer, "storage", None)
    if not isinstance(storage, TensorStorage) or not storage.initialized:
        return 0
    data = tensor_storage_data(storage)
    total = _nbytes(dict(data.items(True, True))) if is_tensor_collection(data) else 0
    frames = getattr(buffer, "frames_nbytes", 0)  # a FrameOnceReplayBuffer's frame ring
    return total * len(storage) // max(storage.max_size, 1) + frames


def _check_space(output_dir: Path, need: int) -> None:
    free = shutil.disk_usage(output_dir).free
    need = int(need * 1.1) + 1_000_000  # pickling overhead, metadata files
    if free < need:
        raise DiskSpaceError(
            f"checkpoint: not enough free disk space in {output_dir}: the checkpoint needs "
            f"about {need / 1e6:,.1f} MB, {free / 1e6:,.1f} MB free; nothing was written and "
            "the previous checkpoint is intact (free some space, then resume)"
        )


def _dump_buffer(buffer, path: Path) -> None:
    """``buffer.dumps(path)``, writing only the filled rows of a partly filled storage."""
    storage = _filled_storage(buffer)
    if storage is None:
        buffer.dumps(path)
        return
    with tensor_storage_rows(storage, len(storage)):  # a view: the dump writes these rows only
        buffer.dumps(path)


def _load_buffer(buffer, path: Path) -> None:
    """``buffer.loads(path)`` for a dump of :func:`_dump_buffer` (filled rows or all)."""
    storage = getattr(buffer, "storage", None)
    meta_file = path / "storage" / "storage_metadata.json"
    if isinstance(storage, TensorStorage) and not storage.initialized and meta_file.is_file():
        meta = json.loads(meta_file.read_text())
        if not meta["is_pytree"] and meta["len"] < storage.max_size:
            from tensordict import TensorDict

            rows = TensorDict.load_memmap(path / "storage")
            if rows.shape[0] < storage.max_size:
                tensor_storage_init(storage, rows[0])  # the full capacity, then the saved rows
                with tensor_storage_rows(storage, rows.shape[0]):
                    buffer.loads(path)
                return
    buffer.loads(path)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    for dirpath, _, filenames in os.walk(root):
        for name in filenames:
            with open(os.path.join(dirpath, name), "rb+") as f:
                os.fsync(f.fileno())
        _fsync_dir(Path(dirpath))


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Writes ``state`` atomically: a crash mid-write leaves the old file intact.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "run" / "checkpoint.pt"  # folders are created
        >>> save_checkpoint(path, {"frames": 1024, "w": torch.ones(2)})
        >>> state = load_checkpoint(path)
        >>> state["frames"], state["w"]
        (1024, tensor([1., 1.]))
        >>> sorted(p.name for p in path.parent.iterdir())  # no temporary file left behind
        ['checkpoint.pt']
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def load_checkpoint(path: str | Path, field: str = "transfer.checkpoint") -> dict[str, Any]:
    """The state saved by :func:`save_checkpoint`, on CPU; a missing file names the field.

    A file that is cut short, overwritten or not a torch file raises
    :class:`CheckpointError` naming ``field`` and the file.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> save_checkpoint(path, {"config": {"mode": "train"}})
        >>> load_checkpoint(str(path))["config"]
        {'mode': 'train'}
        >>> load_checkpoint("no/such/checkpoint.pt")
        Traceback (most recent call last):
        ...
        FileNotFoundError: transfer.checkpoint: no checkpoint at 'no/such/checkpoint.pt'
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{field}: no checkpoint at {str(path)!r}")
    state = _read(path, field)
    if not isinstance(state, dict):
        raise CheckpointError(
            f"{field}: {str(path)!r} holds a {type(state).__name__}, not a torchrl-sosf checkpoint"
        )
    return state


def save_run_checkpoint(output_dir: Path, state: dict[str, Any], buffer=None) -> Path:
    """Saves ``state`` (and ``buffer``'s storage) as the run's checkpoint, atomically.

    ``state["frames"]`` names the buffer folder. Returns the path of ``checkpoint.pt``.
    Only the filled rows of the buffer are written; :class:`DiskSpaceError` (before
    anything is written) when the free disk space is short.

    Examples:
        >>> import logging, tempfile
        >>> logging.getLogger("torchrl").setLevel(logging.WARNING)  # no storage INFO lines
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = save_run_checkpoint(d, {"frames": 4}, rb)
        >>> rb2 = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> load_run_checkpoint(d, rb2)["frames"], len(rb2)
        (4, 4)
    """
    output_dir = Path(output_dir)
    ckpt = output_dir / CHECKPOINT
    state = dict(state)
    output_dir.mkdir(parents=True, exist_ok=True)
    _check_space(output_dir, _nbytes(state) + (_buffer_nbytes(buffer) if buffer is not None else 0))
    keep = None
    if buffer is not None:
        # a fresh name each time, so the folder the current state file names is never touched
        keep = f"{_BUFFER_PREFIX}{int(state['frames'])}-{time.time_ns()}"
        final = output_dir / keep
        tmp = output_dir / f".{keep}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        _dump_buffer(buffer, tmp)
        _fsync_tree(tmp)
        os.rename(tmp, final)
        _fsync_dir(output_dir)
    state["replay_buffer_dir"] = keep
    save_checkpoint(ckpt, state)
    for old in output_dir.iterdir():  # the new pair is complete: drop the older buffers
        if old.name != keep and (
            old.name.startswith(_BUFFER_PREFIX) or old.name.startswith(f".{_BUFFER_PREFIX}")
        ):
            shutil.rmtree(old, ignore_errors=True)
    return ckpt


def load_run_checkpoint(output_dir: Path, buffer=None) -> dict[str, Any] | None:
    """The state saved by :func:`save_run_checkpoint` (``None`` if there is none).

    ``buffer`` is filled from the storage dump the state file names.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> load_run_checkpoint(d) is None  # a new run
        True
        >>> _ = save_run_checkpoint(d, {"frames": 0})  # no buffer: state only
        >>> state = load_run_checkpoint(d)
        >>> state["frames"], state["replay_buffer_dir"]
        (0, None)
    """
    ckpt = Path(output_dir) / CHECKPOINT
    if not ckpt.is_file():
        return None
    state = load_checkpoint(ckpt, field="resume")
    name = state.get("replay_buffer_dir")
    if buffer is not None and name is not None:
        _load_buffer(buffer, Path(output_dir) / name)
    return state


def _is_stateful(obj) -> bool:
    return hasattr(obj, "state_dict") and hasattr(obj, "load_state_dict")


class RunCheckpoint:
    """A run's checkpoint, built from its named components: one keyword per part.

    Each keyword names a component and is its key in ``checkpoint.pt``:

    * an object with ``state_dict``/``load_state_dict`` (model, loss, exploration, ...)
      is saved and restored;
    * a mapping of such objects (the optimisers) is saved and restored entry by entry;
    * a callable or a plain value (the config, the frame counter for readers) is saved
      for readers but not restored; ``None`` is saved as ``None``.

    Components are restored in the order they are named: name the RNG last.
    ``buffer`` is dumped next to the state file (:func:`save_run_checkpoint`); with
    ``save_buffer=False`` it is not (the state file's ``replay_buffer_dir`` is then
    ``None`` and the older dumps are deleted); :meth:`load` of such a state leaves the
    buffer as it is (empty, for a run that resumes: it refills).

    Examples:
        >>> import tempfile
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from tensordict import TensorDict
        >>> net, rb = torch.nn.Linear(2, 1), TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = rb.extend(TensorDict({"x": torch.arange(3.0)}, [3]))
        >>> optim = torch.optim.Adam(net.parameters())
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = RunCheckpoint(d, rb, model=net, optimizers={"all": optim}, frames=lambda: 3).save()
        >>> net2, rb2 = torch.nn.Linear(2, 1), TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> restore = RunCheckpoint(d, rb2, model=net2, optimizers={"all": torch.optim.Adam(
        ...     net2.parameters())}, frames=lambda: 0)
        >>> restore.load(load_run_checkpoint(d))
        >>> torch.equal(net.weight, net2.weight), len(rb2), load_run_checkpoint(d)["frames"]
        (True, 3, 3)
    """

    def __init__(
        self, output_dir: Path, buffer=None, *, save_buffer: bool = True, **components: Any
    ) -> None:
        self.output_dir = Path(output_dir)
        self.buffer = buffer
        self.save_buffer = save_buffer
        self.components = components

    def state_dict(self) -> dict[str, Any]:
        """``{name: state}`` of every component (callables are called)."""
        state: dict[str, Any] = {}
        for name, part in self.components.items():
            if _is_stateful(part):
                state[name] = part.state_dict()
            elif isinstance(part, Mapping) and part and all(map(_is_stateful, part.values())):
                state[name] = {k: v.state_dict() for k, v in part.items()}
            elif isinstance(part, Callable):  # type: ignore[arg-type]
                state[name] = part()
            else:
                state[name] = part
        return state

    def save(self) -> Path:
        """Writes ``checkpoint.pt`` and the buffer (if ``save_buffer``) atomically; returns
        its path."""
        buffer = self.buffer if self.save_buffer else None
        return save_run_checkpoint(self.output_dir, self.state_dict(), buffer)

    def load(self, state: dict[str, Any]) -> None:
        """Restores the buffer from the dump ``state`` names, then every stateful component
        from ``state`` (a :func:`load_run_checkpoint` result), in order."""
        name = state.get("replay_buffer_dir")
        if self.buffer is not None and name is not None:
            _load_buffer(self.buffer, self.output_dir / name)
        for name, part in self.components.items():
            if state.get(name) is None:
                continue
            if _is_stateful(part):
                part.load_state_dict(state[name])
            elif isinstance(part, Mapping) and part and all(map(_is_stateful, part.values())):
                for k, v in part.items():
                    v.load_state_dict(state[name][k])
