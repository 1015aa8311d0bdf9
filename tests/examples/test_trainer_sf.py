"""examples/tutorial/trainer_sf.py: SecondOrderSFLoss inside torchrl.trainers.Trainer with stock hooks."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from torchrl.record.loggers import CSVLogger

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location(
        "trainer_sf", ROOT / "examples" / "tutorial" / "trainer_sf.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_trainer_runs_updates_targets_and_logs(tmp_path):
    logger = CSVLogger("t", log_dir=str(tmp_path))
    trainer = _module().make_trainer(
        4096,
        num_envs=16,
        frames_per_batch=256,
        updates_per_batch=2,
        batch_size=32,
        logger=logger,
        log_interval=256,
        progress_bar=False,
    )
    loss = trainer.loss_module
    online0 = [p.detach().clone() for p in loss.psi_network_params.values(True, True)]
    target0 = [p.detach().clone() for p in loss.target_psi_network_params.values(True, True)]
    trainer.train()
    assert trainer.collected_frames == 4096
    assert trainer.optimiser_steps["steps"] == 16 * 2  # 16 batches x 2 updates
    assert trainer.explore.eps.item() == pytest.approx(0.1)  # annealed over 5/6 of the frames
    online = list(loss.psi_network_params.values(True, True))
    target = list(loss.target_psi_network_params.values(True, True))
    assert any(not torch.equal(a, b) for a, b in zip(online0, online))  # Adam stepped
    assert any(not torch.equal(a, b) for a, b in zip(target0, target))  # SoftUpdate stepped
    assert any(not torch.equal(a, b) for a, b in zip(online, target))  # ... and lags behind
    scalars = {p.stem for p in (tmp_path / "t" / "scalars").glob("*.csv")}
    expected = {
        "loss_psi",
        "loss_lambda",
        "loss_reward",
        "loss_reconstruction",
        "td_error_psi",
        "lambda_trace",
        "psi_norm",
        "r_training",
    }
    assert expected <= scalars, sorted(expected - scalars)


@pytest.mark.slow
def test_trainer_learns_axes_hard():
    torch.set_num_threads(1)
    trainer = _module().make_trainer(60_000, progress_bar=False)
    rewards = []
    trainer.register_op(
        "pre_steps_log", lambda batch: rewards.append(batch["next", "reward"].mean().item())
    )
    trainer.train()
    # a uniformly random policy scores -3.38 per step on the train goals
    assert sum(rewards[-5:]) / 5 > -2.5, rewards[-10:]
