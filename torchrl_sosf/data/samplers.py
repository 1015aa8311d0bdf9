"""``RareEventSampler``: uniform replay with a fixed share of each batch from rare events."""

from __future__ import annotations

from typing import Any

import torch
from tensordict.utils import NestedKey
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage

__all__ = ["RareEventSampler"]


class RareEventSampler(Sampler):
    """Samples ``round(fraction * batch_size)`` indices among the stored transitions whose
    boolean ``key`` is set, the rest uniformly among all of them (with replacement).

    Why: with a sparse goal (Doom: +50 once per successful episode, ~1 transition in
    1,000), a uniform batch of 32 holds a goal transition once every ~30 updates, and
    the reward regression ``r = phi(s')^T o + phi^T A phi`` sees -0.01 everywhere
    else: the goal's reward, and so the value of reaching it, is never learned (see
    docs/envs/doom.md). Drawing a fixed share of each batch among the terminated
    transitions puts the goal in every batch. The psi / Lambda TD targets are unchanged;
    only how often each transition is replayed differs (as with prioritized replay, whose
    sampler needs torchrl's C++ extension, which does not load next to torch 2.13).

    With no flagged transition stored, the whole batch is uniform. The sampler keeps no
    state: the flags are read from the storage at each ``sample`` (a view of one
    ``[len(storage)]`` column, not a copy of the transitions), so a saved and restored
    buffer samples the same way. Needs a :class:`~torchrl.data.TensorStorage` (e.g.
    :class:`~torchrl.data.LazyTensorStorage`) of one dimension.

    Args:
        key: the boolean entry that marks a rare transition. Defaults to
            ``("next", "terminated")``.
        fraction: the share of each batch drawn among the flagged transitions, in
            ``[0, 1)``. Defaults to ``0.125`` (4 of 32).

    Examples:
        >>> import torch
        >>> _ = torch.manual_seed(0)  # the uniform 24 could also draw a flagged one
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> buffer = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(1000), sampler=RareEventSampler(fraction=0.25),
        ...     batch_size=32,
        ... )
        >>> terminated = torch.zeros(1000, 1, dtype=torch.bool)
        >>> terminated[::500] = True  # 2 goal transitions in 1,000
        >>> _ = buffer.extend(TensorDict(
        ...     {"obs": torch.arange(1000), ("next", "terminated"): terminated}, [1000]
        ... ))
        >>> int(buffer.sample()["next", "terminated"].sum())  # 8 of 32, not 0.064
        8
    """

    def __init__(self, key: NestedKey = ("next", "terminated"), fraction: float = 0.125):
        super().__init__()
        if not isinstance(fraction, (int, float)) or isinstance(fraction, bool):
            raise TypeError(f"fraction must be a number in [0, 1), got {fraction!r}")
        if not 0 <= fraction < 1:
            raise ValueError(f"fraction must be in [0, 1), got {fraction!r}")
        self.key = key
        self.fraction = float(fraction)

    def _flags(self, storage: Storage) -> torch.Tensor:
        if not isinstance(storage, TensorStorage) or storage.ndim != 1:
            raise TypeError(
                "RareEventSampler needs a one-dimensional TensorStorage (e.g. "
                f"LazyTensorStorage(size)), got {type(storage).__name__}"
            )
        data = storage[:]  # views of the filled part
        if self.key not in data.keys(include_nested=True):
            raise KeyError(
                f"RareEventSampler: key {self.key!r} is not in the stored transitions "
                f"(they hold {sorted(map(str, data.keys(True, True)))})"
            )
        return data.get(self.key).reshape(len(data), -1).any(-1)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        rare = round(self.fraction * batch_size)
        flagged = self._flags(storage).nonzero().squeeze(-1) if rare else None
        if flagged is None or flagged.numel() == 0:
            return torch.randint(n, (batch_size,)), {}
        # the flagged share first: the batch keeps no order that a loss could rely on
        picks = flagged[torch.randint(flagged.numel(), (rare,))]
        return torch.cat([picks, torch.randint(n, (batch_size - rare,))]), {}

    def _empty(self) -> None:
        pass

    def dumps(self, path) -> None:  # stateless: nothing to write
        pass

    def loads(self, path) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return

    def __repr__(self) -> str:
        return f"{type(self).__name__}(key={self.key!r}, fraction={self.fraction})"
