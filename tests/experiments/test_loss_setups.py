"""The named learning set-ups (``loss=sf_dqn`` | ``loss=paper``): what each sets, that
train.py defaults to ``sf_dqn``, that ``paper`` is the dataclass (paper) routing, and that
reproduce.py applies the one it is given."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_sosf.experiments.config import (
    LOSS_SETUPS,
    ConfigError,
    TrainConfig,
    flatten_config,
    loss_setup,
    register_configs,
    register_loss_setups,
    settings,
    validate,
)
from torchrl_sosf.paper.reproduce import ReproduceConfig, _base_config, _validate

ROOT = Path(__file__).resolve().parents[2]
register_configs()
register_loss_setups()


def _train_config(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "examples" / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))
    return flatten_config(OmegaConf.to_container(cfg, resolve=True))


@pytest.mark.parametrize("name", list(LOSS_SETUPS))
def test_every_setup_sets_valid_fields(name):
    specs = settings()
    for key, value in LOSS_SETUPS[name].items():
        assert key in specs, key
        assert specs[key].allows(value), (key, value)
    cfg = OmegaConf.structured(TrainConfig)
    for key, value in LOSS_SETUPS[name].items():
        OmegaConf.update(cfg, key, value)
    validate(OmegaConf.to_object(cfg))  # a valid run as it stands


def test_paper_setup_is_the_dataclass_defaults_and_sf_dqn_differs_in_each_field():
    specs = settings()
    assert set(LOSS_SETUPS["paper"]) == set(LOSS_SETUPS["sf_dqn"])
    for key, value in LOSS_SETUPS["paper"].items():
        assert value == specs[key].default, key
        assert LOSS_SETUPS["sf_dqn"][key] != value, key


def test_train_script_defaults_to_sf_dqn_and_loss_paper_gives_the_paper_routing():
    default = _train_config()
    for key, value in LOSS_SETUPS["sf_dqn"].items():
        assert default[key] == value, key
    paper = _train_config("loss=paper", "model=linear")
    for key, value in LOSS_SETUPS["paper"].items():
        assert paper[key] == value, key
    assert paper["model.beta"] == 0.0 and paper["model.feature_dim"] == 24  # the model group
    # a field the command line sets wins over the set-up
    mixed = _train_config("loss.q_td_weight=0.25")
    assert mixed["loss.q_td_weight"] == 0.25 and mixed["model.phi_norm"] == "l2"


def test_reproduce_applies_its_setup_before_its_overrides(tmp_path):
    rc = ReproduceConfig(loss="paper", overrides={"loss.double_q": True})
    cfg = _base_config(rc, "hard", "second_order", 0, tmp_path)
    assert (cfg.model.phi_norm, cfg.loss.q_td_weight, cfg.loss.double_q) == ("none", 0.0, True)
    cfg = _base_config(ReproduceConfig(), "easy", "linear", 1, tmp_path)
    assert (cfg.model.phi_norm, cfg.loss.q_td_weight) == ("l2", 1.0)  # sf_dqn, the default
    assert cfg.model.beta == 0.0  # the model's own fields stay


def test_unknown_setup_is_a_named_error():
    with pytest.raises(ConfigError, match=r"loss must be one of \('paper', 'sf_dqn'\), got 'dqn'"):
        loss_setup("dqn")
    with pytest.raises(ConfigError, match="loss must be one of"):
        _validate(ReproduceConfig(loss="dqn"))


def test_reproduce_reuses_only_runs_of_its_setup(tmp_path):
    """runs=reuse reads a finished run back only if it was trained with the same set-up;
    a config.yaml from before a field existed counts as that field's default."""
    from torchrl_sosf.experiments.config import as_dict
    from torchrl_sosf.paper.reproduce import _same_setup

    paper = _base_config(ReproduceConfig(loss="paper"), "hard", "second_order", 0, tmp_path)
    sf_dqn = _base_config(ReproduceConfig(), "hard", "second_order", 0, tmp_path)
    OmegaConf.save(as_dict(paper), tmp_path / "config.yaml")
    assert _same_setup(tmp_path, paper) and not _same_setup(tmp_path, sf_dqn)
    old = as_dict(paper)
    del old["model"]["phi_norm"]  # written before model.phi_norm existed
    OmegaConf.save(old, tmp_path / "config.yaml")
    assert _same_setup(tmp_path, paper) and not _same_setup(tmp_path, sf_dqn)


def test_reacher_keeps_the_paper_setup_unless_asked():
    """env=reacher (and the reproduction's Reacher presets) pick loss=paper, the set-up its
    results were measured with; loss=sf_dqn on the command line still wins."""
    reacher = _train_config("env=reacher")
    for key, value in LOSS_SETUPS["paper"].items():
        assert reacher[key] == value, key
    chosen = _train_config("env=reacher", "loss=sf_dqn")
    for key, value in LOSS_SETUPS["sf_dqn"].items():
        assert chosen[key] == value, key
    presets = ROOT / "examples" / "paper_configs" / "reproduce" / "preset"
    for name in ("reacher", "reacher_fast", "reacher_paper"):
        assert OmegaConf.load(presets / f"{name}.yaml")["loss"] == "paper", name
