"""Experiment plumbing: structured configs, builders of stock TorchRL pieces, the run loop."""

from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate
from torchrl_sosf.experiments.loop import (
    RunResult,
    evaluate_policy,
    load_checkpoint,
    run,
    save_checkpoint,
    to_config,
)

__all__ = [
    "ConfigError",
    "TrainConfig",
    "validate",
    "RunResult",
    "run",
    "evaluate_policy",
    "to_config",
    "save_checkpoint",
    "load_checkpoint",
]
