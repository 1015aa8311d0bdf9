"""What the losses read from a batch, checked before they read it.

A missing key or an action in the wrong encoding would otherwise surface as an
``AttributeError`` on ``None`` or an index error deep inside torch; here it is one
message naming the key, the layout the loss expects and what the batch holds.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["check_batch"]


class _MissingKey(KeyError):
    """A ``KeyError`` whose message prints as written (``KeyError`` quotes it)."""

    def __str__(self) -> str:
        return str(self.args[0])


def _key(key: NestedKey) -> str:
    return repr(key if isinstance(key, str) else tuple(key))


def _next(key: NestedKey) -> tuple[str, ...]:
    return ("next", *((key,) if isinstance(key, str) else key))


def _shape(shape: Any) -> str:
    return "[" + ", ".join(str(int(s)) for s in shape) + "]"


def check_batch(loss: Any, tensordict: TensorDictBase, *, action: bool = True) -> None:
    """Raises if ``tensordict`` lacks a key ``loss`` reads, or holds an action the value
    operator cannot index.

    ``loss`` is a :class:`~torchrl_sosf.objectives.SecondOrderSFLoss` or
    :class:`~torchrl_sosf.objectives.SFRewardLoss` (its ``value_operator`` and
    ``tensor_keys``); ``action=False`` for a loss that does not read the action.

    Raises:
        KeyError: naming the missing key and its expected layout.
        ValueError: an action that is not in the operator's encoding (one-hot
            ``[*B, num_actions]``, or categorical ``[*B]`` / ``[*B, 1]``).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> from torchrl_sosf.objectives import SecondOrderSFLoss
        >>> loss = SecondOrderSFLoss(make_sf_mlp(4, 3, feature_dim=5, beta=1.0), gamma=0.9)
        >>> data = TensorDict({"observation": torch.zeros(8, 4)}, [8])
        >>> try:
        ...     check_batch(loss, data)
        ... except KeyError as err:
        ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
        SecondOrderSFLoss: the batch has no ('next', 'observation') (expected [8, ...],
        the next observation); it holds 'observation'
    """
    name = type(loss).__name__
    op, keys, batch = loss.value_operator, loss.tensor_keys, tensordict.shape
    b = _shape(batch)
    expected: list[tuple[NestedKey, str]] = []
    if action:
        expected += [(key, f"{b[:-1]}, ...], the observation") for key in op.observation_keys]
    expected += [
        (_next(key), f"{b[:-1]}, ...], the next observation") for key in op.observation_keys
    ]
    expected.append((_next(keys.reward), f"{b[:-1]}, 1] or {b}, the reward"))
    if action:
        expected.append((_next(keys.terminated), f"{b[:-1]}, 1] bool, the termination flag"))
        n = op.num_actions
        layout = (
            f"one-hot {b[:-1]}, {n}]"
            if op.action_space == "one-hot"
            else f"categorical {b} or {b[:-1]}, 1] indices"
        )
        expected.append((keys.action, f"{layout}, the action taken"))
    held = None
    for key, layout in expected:
        if tensordict.get(key, None) is None:
            if held is None:
                leaves = tensordict.keys(include_nested=True, leaves_only=True)
                held = ", ".join(sorted(map(_key, leaves))) or "nothing"
            raise _MissingKey(
                f"{name}: the batch has no {_key(key)} (expected {layout}); it holds {held}"
            )
    if action:
        _check_action(name, op, tensordict.get(keys.action), batch, keys.action)


def _check_action(name: str, op: Any, value: torch.Tensor, batch: torch.Size, key) -> None:
    n = op.num_actions
    if op.action_space == "one-hot":
        if tuple(value.shape) != (*batch, n):
            raise ValueError(
                f"{name}: {key!r} must be one-hot of shape {_shape((*batch, n))}, got shape "
                f"{_shape(value.shape)} ({value.dtype}); for action indices build the value "
                "operator with action_space='categorical'"
            )
    elif tuple(value.shape) not in (tuple(batch), (*batch, 1)):
        raise ValueError(
            f"{name}: {key!r} must hold action indices of shape {_shape(batch)} or "
            f"{_shape((*batch, 1))} (action_space='categorical'), got shape "
            f"{_shape(value.shape)} ({value.dtype})"
        )
