"""A transfer run takes the model's input layout (Axes ``env.observation``) from its checkpoint."""

from __future__ import annotations

import pytest

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import save_checkpoint
from torchrl_sosf.experiments.config import TrainConfig, as_dict
from torchrl_sosf.experiments.loop import _transfer_source


def _trained_checkpoint(path, observation: str | None):
    """A training checkpoint of an easy-Axes model on ``observation`` (None: a checkpoint
    written before the option existed, whose config has no ``env.observation``)."""
    cfg = TrainConfig()
    cfg.env.variant = "easy"
    cfg.env.observation = observation or "contextual"
    model = builders.make_model(cfg, builders.make_env(cfg.env, num_envs=1, seed=0))
    config = as_dict(cfg)
    if observation is None:
        del config["env"]["observation"]
    save_checkpoint(path, {"config": config, "model": model.state_dict()})
    return model


@pytest.mark.parametrize(
    "trained, asked, expected",
    [
        ("paper", "contextual", "paper"),
        ("contextual", "paper", "contextual"),
        (None, "paper", "contextual"),
    ],
)
def test_transfer_keeps_the_checkpoints_observation(tmp_path, trained, asked, expected):
    path = tmp_path / "checkpoint.pt"
    trained_model = _trained_checkpoint(path, trained)
    cfg = TrainConfig(mode="transfer")
    cfg.env.variant = "hard"  # replaced too: the checkpoint's variant
    cfg.env.observation = asked  # what the CLI says; the checkpoint wins
    cfg.env.goals = "test"
    cfg.transfer.checkpoint = str(path)
    state = _transfer_source(cfg)
    assert cfg.env.variant == "easy" and cfg.env.observation == expected
    # the model built from the updated config takes the trained weights (R^8 or R^13 input)
    env = builders.make_env(cfg.env, num_envs=2, seed=0)
    model = builders.make_model(cfg, env)
    model.load_state_dict(state["model"])
    assert env.reset()["observation"].shape[-1] == (8 if expected == "paper" else 13)
    assert model(env.reset())["action_value"].shape == (2, 4)
    assert sum(p.numel() for p in model.parameters()) == sum(
        p.numel() for p in trained_model.parameters()
    )
