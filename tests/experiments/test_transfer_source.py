"""A transfer run takes the model's input layout (Axes ``env.observation``) from its
checkpoint, in the run set-up (``prepare_run``), before the config is validated."""

from __future__ import annotations

import pytest
import torch

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import CheckpointError, save_checkpoint
from torchrl_sosf.experiments.config import ConfigError, TrainConfig, as_dict
from torchrl_sosf.experiments.run_setup import prepare_run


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
    cfg.output_dir = str(tmp_path / "run")
    setup = prepare_run(cfg)
    state = setup.trained
    assert setup.cfg is cfg  # finished in place, before the one validation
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


def _transfer_config(tmp_path, checkpoint) -> TrainConfig:
    cfg = TrainConfig(mode="transfer", output_dir=str(tmp_path / "run"))
    cfg.env.goals = "test"
    cfg.transfer.checkpoint = None if checkpoint is None else str(checkpoint)
    return cfg


def test_the_one_validation_sees_the_checkpoints_fields(tmp_path):
    """prepare_run applies the checkpoint's model fields before it validates: a bad field
    read from the checkpoint is refused by name, and no run folder is made."""
    path = tmp_path / "checkpoint.pt"
    _trained_checkpoint(path, "contextual")
    saved = torch.load(path, weights_only=False)
    saved["config"]["model"]["feature_dim"] = 0
    save_checkpoint(path, saved)
    with pytest.raises(ConfigError, match=r"^model\.feature_dim must be"):
        prepare_run(_transfer_config(tmp_path, path))
    assert not (tmp_path / "run").exists()


def test_transfer_without_a_checkpoint_names_the_field(tmp_path):
    with pytest.raises(ConfigError, match="transfer.checkpoint must be the path of a training"):
        prepare_run(_transfer_config(tmp_path, None))


def test_transfer_refuses_a_checkpoint_of_another_env_or_no_training_checkpoint(tmp_path):
    path = tmp_path / "checkpoint.pt"
    _trained_checkpoint(path, "contextual")
    cfg = _transfer_config(tmp_path, path)
    cfg.env.name = "reacher"
    with pytest.raises(ConfigError, match="was trained on env 'axes', this run's env.name is"):
        prepare_run(cfg)
    save_checkpoint(path, {"model": {}})
    with pytest.raises(CheckpointError, match="is not a torchrl-sosf training checkpoint"):
        prepare_run(_transfer_config(tmp_path, path))
    assert not (tmp_path / "run").exists()
