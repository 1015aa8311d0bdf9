"""The docstring examples of the core package run (doctest)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "torchrl_sosf.modules.packed",
    "torchrl_sosf.modules.reward",
    "torchrl_sosf.modules.value_operator",
    "torchrl_sosf.modules.models",
    "torchrl_sosf.objectives.sf_loss",
    "torchrl_sosf.experiments.config",
    "torchrl_sosf.envs.axes",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
