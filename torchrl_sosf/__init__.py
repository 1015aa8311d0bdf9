"""torchrl-sosf: Second-Order Rewards for Successor Features on TorchRL.

The library is four subpackages, loaded on first use (``import torchrl_sosf`` alone
imports none of them): :mod:`torchrl_sosf.objectives` (the losses),
:mod:`torchrl_sosf.modules` (the successor-feature operator, heads and exploration),
:mod:`torchrl_sosf.envs` and :mod:`torchrl_sosf.data` (replay-buffer parts). The
training loop is :mod:`torchrl_sosf.experiments`; the paper's tables and figures are
:mod:`torchrl_sosf.paper`. Neither is imported by the library, nor are Hydra and
matplotlib.

Examples:
    >>> import torchrl_sosf
    >>> torchrl_sosf.objectives.SecondOrderSFLoss.__name__
    'SecondOrderSFLoss'
"""

import importlib

__version__ = "0.1.0"

_LIBRARY = ("objectives", "modules", "envs", "data")


def __getattr__(name: str):
    if name in _LIBRARY:
        return importlib.import_module(f"torchrl_sosf.{name}")
    raise AttributeError(f"module 'torchrl_sosf' has no attribute {name!r}")
