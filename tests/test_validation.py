"""torchrl_sosf._validation: the argument checks every env and module calls.

Each check is tested on what it accepts (and converts), what it refuses, and the exact
message: the argument's name, the allowed values and the value got.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from torchrl_sosf._validation import (
    check_batch_size,
    check_choice,
    check_int,
    check_ints,
    check_number,
    is_int,
    is_number,
)


def _raises(message: str):
    return pytest.raises(ValueError, match="^" + re.escape(message) + "$")


@pytest.mark.parametrize(
    "value, expected",
    [(3, True), (np.int64(3), True), (-2, True), (True, False), (3.0, False), ("3", False)],
)
def test_is_int(value, expected):
    assert is_int(value) is expected


@pytest.mark.parametrize(
    "value, expected",
    [
        (0.5, True),
        (2, True),
        (np.float32(0.25), True),
        (float("nan"), False),
        (float("inf"), False),
        (False, False),
        ("0.5", False),
        (None, False),
    ],
)
def test_is_number(value, expected):
    assert is_number(value) is expected


def test_check_choice():
    assert check_choice("variant", "hard", ("easy", "hard")) == "hard"
    assert check_choice("region", None, (None, "x>0")) is None
    assert check_choice("act", "tanh", {"relu": 1, "tanh": 2}) == "tanh"  # a dict's keys
    with _raises("variant must be one of ('easy', 'hard'), got 'medium'"):
        check_choice("variant", "medium", ("easy", "hard"))
    with _raises("act must be one of ('relu', 'tanh'), got 'gelu'"):
        check_choice("act", "gelu", {"relu": 1, "tanh": 2})
    with _raises("goals must be one of ('train', 'test'), got 1"):
        check_choice("goals", 1, ["train", "test"])
    with _raises("goals must be one of ('train', 'test'), got ['train']"):
        check_choice("goals", ["train"], ("train", "test"))  # unhashable, not in the tuple


def test_check_int():
    assert check_int("n", 5) == 5 and type(check_int("n", np.int32(5))) is int
    assert check_int("n", 0, 0) == 0 and check_int("n", 255, 0, 255) == 255
    with _raises("n must be an int, got 2.5"):
        check_int("n", 2.5)
    with _raises("n must be an int, got True"):
        check_int("n", True)
    with _raises("max_steps must be a positive int, got 0"):
        check_int("max_steps", 0, 1)
    with _raises("num_hidden must be an int >= 0, got -1"):
        check_int("num_hidden", -1, 0)
    with _raises("light must be an int in [0, 255], got 256"):
        check_int("light", 256, 0, 255)
    with _raises("n must be an int <= 3, got 4"):
        check_int("n", 4, maximum=3)


def test_check_number():
    assert check_number("x", 2) == 2.0 and type(check_number("x", 2)) is float
    assert check_number("p", 0, minimum=0, maximum=1) == 0.0
    assert check_number("p", 1, minimum=0, maximum=1) == 1.0
    with _raises("x must be a finite number, got inf"):
        check_number("x", float("inf"))
    with _raises("x must be a finite number, got '1'"):
        check_number("x", "1")
    with _raises("x must be a finite number, got False"):
        check_number("x", False)
    with _raises("alpha_init must be a finite number >= 0, got -0.5"):
        check_number("alpha_init", -0.5, minimum=0)
    with _raises("p must be a finite number in [0, 1], got 1.5"):
        check_number("p", 1.5, minimum=0, maximum=1)
    with _raises("x must be a finite number <= 2, got 3"):
        check_number("x", 3, maximum=2)


def test_check_ints():
    assert check_ints("strides", 2, 3, broadcast=True) == (2, 2, 2)
    assert check_ints("strides", [4, 2], 2, broadcast=True) == (4, 2)
    shape = check_ints("shape", torch.Size([12, 84, 84]), 3, minimum=1, what="(C, H, W)")
    assert shape == (12, 84, 84) and type(shape) is tuple
    with _raises("strides must be an int or 2 ints, got (4, 2, 1)"):
        check_ints("strides", (4, 2, 1), 2, broadcast=True)
    with _raises("strides must be an int or 2 ints, got (4, 2.0)"):
        check_ints("strides", (4, 2.0), 2, broadcast=True)
    with _raises("shape must be (C, H, W) of positive ints, got (12, 0, 84)"):
        check_ints("shape", (12, 0, 84), 3, minimum=1, what="(C, H, W)")
    with _raises("shape must be 3 positive ints, got 5"):
        check_ints("shape", 5, 3, minimum=1)  # no broadcast: one int is not a shape
    with _raises("pad must be an int >= 0 or 2 ints >= 0, got (-1, 0)"):
        check_ints("pad", (-1, 0), 2, minimum=0, broadcast=True)


def test_check_batch_size():
    assert check_batch_size(4) == torch.Size([4])
    assert check_batch_size(np.int64(4)) == torch.Size([4])
    assert check_batch_size([2, 3]) == torch.Size([2, 3])
    assert check_batch_size(torch.Size([5])) == torch.Size([5])
    assert check_batch_size(()) == torch.Size([])
    message = (
        "batch_size must be an int or a tuple/torch.Size of positive ints (() for a single "
        "env), got {!r}"
    )
    for bad in (0, (0,), (2, -1), True, (True,), "four", 2.0, (2.0,), None):
        with _raises(message.format(bad)):
            check_batch_size(bad)


def _int_arguments():
    """``(name, minimum, build)``: int arguments of the library that go through ``check_int``."""
    from torchrl.data import LazyTensorStorage

    from torchrl_sosf.data import FrameOnceReplayBuffer, NStepReturns
    from torchrl_sosf.envs.restart import RestartingEnv
    from torchrl_sosf.modules import LambdaNoiseExploration, make_sf_mlp, packed_size

    def no_env():  # never built: the argument is checked first
        raise AssertionError("env_fn called before max_restarts was checked")

    op = make_sf_mlp(3, 2, feature_dim=2)
    return [
        ("n_steps", 1, lambda v: NStepReturns(v, 0.9).n_steps),
        ("feature_dim", 1, packed_size),
        ("num_actions", 1, lambda v: make_sf_mlp(3, v, feature_dim=2).num_actions),
        (
            "annealing_num_steps",
            1,
            lambda v: LambdaNoiseExploration(op, annealing_num_steps=v).annealing_num_steps,
        ),
        ("max_restarts", 0, lambda v: RestartingEnv(no_env, max_restarts=v)),
        (
            "frame_stack",
            1,
            lambda v: (
                FrameOnceReplayBuffer(storage=LazyTensorStorage(4), frame_stack=v).frame_stack
            ),
        ),
    ]


def test_library_int_arguments_share_the_check():
    """Each refuses ``minimum - 1``, a float and a bool with check_int's message, and takes
    a NumPy integer as a Python ``int``."""
    for name, minimum, build in _int_arguments():
        allowed = "a positive int" if minimum == 1 else f"an int >= {minimum}"
        for bad in (minimum - 1, 2.0, True):
            with pytest.raises(
                ValueError, match=re.escape(f"{name} must be {allowed}, got {bad!r}")
            ):
                build(bad)
        if name != "max_restarts":
            value = build(np.int64(2))
            assert value == (3 if name == "feature_dim" else 2) and type(value) is int, name
