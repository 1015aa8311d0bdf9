"""Argument checks shared by the envs, modules and configs: one message style everywhere.

Each ``check_*`` returns the value (converted: ``int``, ``float``, ``tuple``,
``torch.Size``) or raises a ``ValueError`` that names the argument, says what it must
be and repeats what it got::

    variant must be one of ('easy', 'hard'), got 'medium'

``bool`` is never accepted where a number is expected (``True`` is an ``int`` to
Python, but ``max_steps=True`` is a mistake). ``is_int`` and ``is_number`` are the
predicates behind the checks, for callers that phrase their own message
(:func:`torchrl_sosf.experiments.config.validate`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import Any

import torch

__all__ = [
    "is_int",
    "is_number",
    "check_choice",
    "check_int",
    "check_number",
    "check_ints",
    "check_batch_size",
]


def is_int(value: Any) -> bool:
    """``True`` for a Python or NumPy integer, ``False`` for ``bool`` and anything else.

    Examples:
        >>> is_int(3), is_int(True), is_int(3.0)
        (True, False, False)
    """
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """``True`` for a finite real number (``int`` or ``float``, not ``bool``, not NaN/inf).

    Examples:
        >>> is_number(0.5), is_number(2), is_number(float("nan")), is_number(False)
        (True, True, False, False)
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def check_choice(name: str, value: Any, allowed: Iterable[Any]) -> Any:
    """``value`` if it is one of ``allowed`` (keys, if ``allowed`` is a dict).

    Examples:
        >>> check_choice("variant", "easy", ("easy", "hard"))
        'easy'
        >>> check_choice("variant", "medium", ("easy", "hard"))
        Traceback (most recent call last):
        ...
        ValueError: variant must be one of ('easy', 'hard'), got 'medium'
    """
    allowed = tuple(allowed)
    try:
        ok = value in allowed
    except TypeError:  # e.g. an unhashable value against a tuple of tensors
        ok = False
    if not ok:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def _int_range(minimum: int | None, maximum: int | None) -> str:
    if minimum is not None and maximum is not None:
        return f"an int in [{minimum}, {maximum}]"
    if minimum == 1:
        return "a positive int"
    if minimum is not None:
        return f"an int >= {minimum}"
    if maximum is not None:
        return f"an int <= {maximum}"
    return "an int"


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``int(value)`` if ``value`` is an integer in ``[minimum, maximum]`` (either end open).

    Examples:
        >>> check_int("max_steps", 25, 1)
        25
        >>> check_int("max_steps", 0, 1)
        Traceback (most recent call last):
        ...
        ValueError: max_steps must be a positive int, got 0
        >>> check_int("light", 300, 0, 255)
        Traceback (most recent call last):
        ...
        ValueError: light must be an int in [0, 255], got 300
    """
    if (
        not is_int(value)
        or (minimum is not None and value < minimum)
        or (maximum is not None and value > maximum)
    ):
        raise ValueError(f"{name} must be {_int_range(minimum, maximum)}, got {value!r}")
    return int(value)


def check_number(
    name: str, value: Any, *, minimum: float | None = None, maximum: float | None = None
) -> float:
    """``float(value)`` if ``value`` is a finite number in ``[minimum, maximum]``.

    Examples:
        >>> check_number("alpha_init", 2)
        2.0
        >>> check_number("alpha_init", -1.0, minimum=0)
        Traceback (most recent call last):
        ...
        ValueError: alpha_init must be a finite number >= 0, got -1.0
        >>> check_number("random_prob", float("nan"), minimum=0, maximum=1)
        Traceback (most recent call last):
        ...
        ValueError: random_prob must be a finite number in [0, 1], got nan
    """
    if (
        not is_number(value)
        or (minimum is not None and value < minimum)
        or (maximum is not None and value > maximum)
    ):
        if minimum is not None and maximum is not None:
            bound = f" in [{minimum:g}, {maximum:g}]"
        elif minimum is not None:
            bound = f" >= {minimum:g}"
        elif maximum is not None:
            bound = f" <= {maximum:g}"
        else:
            bound = ""
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")
    return float(value)


def check_ints(
    name: str,
    value: Any,
    length: int,
    *,
    minimum: int | None = None,
    broadcast: bool = False,
    what: str | None = None,
) -> tuple[int, ...]:
    """A tuple of ``length`` integers ``>= minimum``; with ``broadcast``, one int is repeated.

    ``what`` names the entries in the message (``"(channels, height, width)"``).

    Examples:
        >>> check_ints("strides", 2, 3, broadcast=True)
        (2, 2, 2)
        >>> check_ints("strides", (4, 2, 1), 2, broadcast=True)
        Traceback (most recent call last):
        ...
        ValueError: strides must be an int or 2 ints, got (4, 2, 1)
        >>> check_ints("shape", (3, 0, 84), 3, minimum=1, what="(channels, height, width)")
        Traceback (most recent call last):
        ...
        ValueError: shape must be (channels, height, width) of positive ints, got (3, 0, 84)
    """
    if broadcast and is_int(value):
        value = (value,) * length
    try:
        items = tuple(value)
    except TypeError:
        items = None
    if (
        items is None
        or len(items) != length
        or not all(is_int(v) and (minimum is None or v >= minimum) for v in items)
    ):
        kind = {None: "ints", 1: "positive ints"}.get(minimum, f"ints >= {minimum}")
        if what is not None:
            allowed = f"{what} of {kind}"
        elif broadcast:
            one = {None: "an int", 1: "a positive int"}.get(minimum, f"an int >= {minimum}")
            allowed = f"{one} or {length} {kind}"
        else:
            allowed = f"{length} {kind}"
        raise ValueError(f"{name} must be {allowed}, got {items if items is not None else value!r}")
    return tuple(int(v) for v in items)


def check_batch_size(batch_size: Any) -> torch.Size:
    """An env's batch shape: an int or a tuple / list / ``torch.Size`` of positive ints.

    ``()`` is a single, unbatched env.

    Examples:
        >>> check_batch_size(4), check_batch_size((2, 3)), check_batch_size(())
        (torch.Size([4]), torch.Size([2, 3]), torch.Size([]))
        >>> check_batch_size((0,))
        Traceback (most recent call last):
        ...
        ValueError: batch_size must be an int or a tuple/torch.Size of positive ints (() for a
        single env), got (0,)
    """
    dims = (batch_size,) if is_int(batch_size) else batch_size
    if not isinstance(dims, (tuple, list, torch.Size)) or not all(
        is_int(d) and d >= 1 for d in dims
    ):
        raise ValueError(
            "batch_size must be an int or a tuple/torch.Size of positive ints (() for a "
            f"single env), got {batch_size!r}"
        )
    return torch.Size([int(d) for d in dims])
