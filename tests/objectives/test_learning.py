"""Slow: the default training loop actually learns Axes-hard (CI runs `-m slow`)."""

from __future__ import annotations

import pytest

from torchrl_sosf.experiments import TrainConfig, run


@pytest.mark.slow
@pytest.mark.parametrize("model", ["second_order", "linear"])
def test_default_loop_learns_axes_hard(tmp_path, model):
    cfg = TrainConfig()
    if model == "linear":
        cfg.model.name, cfg.model.beta, cfg.model.feature_dim = "linear", 0.0, 24
    cfg.collector.total_frames = 120_000
    cfg.exploration.annealing_frames = 60_000
    cfg.eval.interval_frames = 0
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(tmp_path), False, "none"
    result = run(cfg)
    # uniform random scores about -3.43 per step; a learned policy is far better
    assert result.score > -2.0, result.score
    assert result.eval_score > -2.0, result.eval_score
