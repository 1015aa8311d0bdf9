"""Half-random Axes through the config (``env.random_region``): random only for x > 0.

The env itself is tested in test_axes_env.py; here the path used by the Figure 5
command (``EnvConfig`` -> ``builders.make_env``) is checked statistically, per column
of cells: every column with x > 0 flips the chosen move with probability
``3/4 * random_prob`` (a replacement is uniform over the 4 actions, so 1 in 4 keeps
the move), within a binomial tolerance; no column with x <= 0 ever flips.
"""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import AxesEnvConfig


def _rollout(cfg: AxesEnvConfig, steps: int = 40):
    env = builders.make_env(cfg, num_envs=1024, seed=3)
    torch.manual_seed(4)  # random actions (rollout without a policy) use the global generator
    r = env.rollout(steps, break_when_any_done=False)
    intended = env.action_displacements[r["action"].float().argmax(-1)]
    moved = r["next", "position"] - r["position"]
    flipped = ~torch.isclose(moved, intended, atol=1e-4).all(-1)
    column = torch.round(r["position"][..., 0] / env.step_size).long()
    # a chosen move into the arena's wall does not move the agent: leave those out
    free = (r["position"] + intended).abs().amax(-1) < env.arena_half_width + 1e-4
    return env, flipped[free], column[free]


@pytest.mark.parametrize("prob", [0.5, 0.2])
def test_config_half_random_flips_only_for_positive_x(prob):
    env, flipped, column = _rollout(
        AxesEnvConfig(variant="hard", random_region="x>0", random_prob=prob)
    )
    assert env.random_region == "x>0" and env.random_prob == prob
    expected = 0.75 * prob
    checked = 0
    for c in column.unique().tolist():
        cell = flipped[column == c]
        if c <= 0:
            assert not cell.any(), f"column x = {c} steps is not deterministic"
        elif cell.numel() >= 2_000:
            tol = 4.5 * math.sqrt(expected * (1 - expected) / cell.numel())
            assert cell.float().mean().item() == pytest.approx(expected, abs=tol), c
            checked += 1
    assert checked >= 3  # x = 1, 2, 3 steps at least
    assert (column <= 0).sum() > 10_000


def test_config_default_is_deterministic():
    env, flipped, column = _rollout(AxesEnvConfig(variant="hard"))
    assert env.random_region is None
    assert (column > 0).sum() > 10_000 and not flipped.any()
