"""Transfer modes (``transfer.mode``: reward / sf / finetune): what each re-learns, its
target network, resume, and the errors of a checkpoint a mode cannot take."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tiny_runs import die_at_batch, tiny_config

from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate
from torchrl_sosf.experiments.loop import run


def _cfg(out: Path, **overrides) -> TrainConfig:
    sf_dqn = {"loss.q_td_weight": 1.0, "loss.double_q": True}  # loss=sf_dqn's TD loss on Q
    return tiny_config(out, **{**sf_dqn, **overrides})


def _transfer_cfg(out: Path, source: Path, mode: str, **overrides) -> TrainConfig:
    return _cfg(
        out,
        mode="transfer",
        **{"env.goals": "test", "transfer.checkpoint": str(source), "transfer.mode": mode},
        **overrides,
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return run(_cfg(tmp_path_factory.mktemp("train")))


def _state(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=False)["model"]


def _changed(before: dict, after: dict, prefix: str) -> list[bool]:
    return [not torch.equal(before[k], after[k]) for k in before if k.startswith(prefix)]


# the parts each mode re-learns (True) or keeps as trained (False)
LEARNS = {
    "reward": {"encoder.": False, "psi_head.": False, "lambda_head.": False, "reward.": True},
    "sf": {"encoder.": False, "psi_head.": True, "lambda_head.": True, "reward.": True},
    "finetune": {"encoder.": True, "psi_head.": True, "lambda_head.": True, "reward.": True},
}


@pytest.mark.parametrize("mode", sorted(LEARNS))
def test_each_mode_learns_its_parts_and_keeps_the_rest(tmp_path, trained, mode):
    result = run(_transfer_cfg(tmp_path, trained.checkpoint, mode))
    before, after = _state(trained.checkpoint), _state(result.checkpoint)
    assert before.keys() == after.keys()
    for prefix, learns in LEARNS[mode].items():
        changed = _changed(before, after, prefix)
        assert changed, prefix
        assert all(changed) if learns else not any(changed), (mode, prefix, changed)
    saved = torch.load(result.checkpoint, weights_only=False)
    # sf and finetune bootstrap, so they keep lagged copies; reward-only bootstraps nothing
    has_target = any("target_" in k for k in saved["loss"])
    assert has_target == (mode != "reward")
    # the decoder: trained only by finetune's reconstruction loss
    decoder = _changed(before, after, "decoder.")
    assert decoder and all(decoder) == (mode == "finetune") and any(decoder) == (mode == "finetune")


def test_sf_mode_resets_the_reward_and_finetune_keeps_it(tmp_path, trained, monkeypatch):
    """sf restarts o, L, R from transfer.init_value (+ noise), as reward does; finetune starts
    from the trained weights: with lr 0 the saved model is the trained one, bit for bit."""
    before = _state(trained.checkpoint)
    for mode in ("sf", "finetune"):
        out = tmp_path / mode
        cfg = _transfer_cfg(
            out, trained.checkpoint, mode, **{"transfer.init_noise": 0.0, "optim.lr": 1e-30}
        )
        after = _state(run(cfg).checkpoint)
        if mode == "sf":
            assert torch.allclose(after["reward.o"], torch.full_like(after["reward.o"], 0.1))
        else:
            assert all(torch.allclose(before[k], after[k], atol=1e-20) for k in before)


def test_sf_transfer_resume_matches_an_uninterrupted_run(tmp_path, trained, monkeypatch):
    whole = run(_transfer_cfg(tmp_path / "whole", trained.checkpoint, "sf"))
    die_at_batch(monkeypatch, 5)
    with pytest.raises(KeyboardInterrupt):
        run(_transfer_cfg(tmp_path / "cut", trained.checkpoint, "sf"))
    monkeypatch.undo()
    got = run(_transfer_cfg(tmp_path / "cut", trained.checkpoint, "sf", resume=True))
    assert got.score == whole.score and got.eval_score == whole.eval_score
    a, b = (torch.load(p, weights_only=False) for p in (got.checkpoint, whole.checkpoint))
    assert all(torch.equal(a["loss"][k], b["loss"][k]) for k in b["loss"])


def test_an_unknown_mode_is_named(tmp_path):
    cfg = _cfg(tmp_path, mode="transfer", **{"transfer.checkpoint": "x.pt"})
    cfg.transfer.mode = "psi"
    with pytest.raises(ConfigError, match=r"transfer\.mode.*'reward', 'sf', 'finetune'"):
        validate(cfg)


@pytest.mark.parametrize("mode", ["sf", "finetune"])
def test_a_multitask_transfer_adds_the_test_rows_and_retrains_policy_t_mod_p(tmp_path, mode):
    """Axes, 4 training policies: the test goals 4..7 get reward rows 4..7 and retrain
    policy slots 0..3 (test goal 4 + k trains policy k); rows 0..3 get no gradient."""
    multitask = {"model.num_policies": 4, "model.observation_key": "position"}
    source = run(_cfg(tmp_path / "train", **multitask))
    result = run(_transfer_cfg(tmp_path / "t", source.checkpoint, mode, **{"transfer.gpi": False}))
    before, after = _state(source.checkpoint), _state(result.checkpoint)
    assert before["reward.o"].shape == (4, 8) and after["reward.o"].shape == (8, 8)
    torch.testing.assert_close(after["reward.o"][:4], before["reward.o"])
    assert not torch.equal(after["reward.o"][4:], torch.full((4, 8), 0.1))  # learned + noise
    heads = _changed(before, after, "psi_head.")
    assert heads and all(heads)
    assert any(_changed(before, after, "encoder.")) == (mode == "finetune")


def test_a_checkpoint_of_another_env_is_named(tmp_path, trained):
    cfg = _transfer_cfg(tmp_path / "t", trained.checkpoint, "sf", **{"env.name": "reacher"})
    with pytest.raises(
        ConfigError, match=r"trained on env 'axes', this run's env.name is 'reacher'"
    ):
        run(cfg)
