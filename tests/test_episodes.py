"""EpisodeReturns: per-episode returns across collector batches."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.experiments.episodes import EpisodeReturns


def _reference_returns(reward: torch.Tensor, done: torch.Tensor) -> list[tuple[int, float]]:
    """(frame at which it ended, return) of every finished episode, env by env, brute force."""
    num_envs, steps = reward.shape
    out = []
    for i in range(num_envs):
        total = 0.0
        for t in range(steps):
            total += reward[i, t].item()
            if done[i, t]:
                out.append(((t + 1) * num_envs, total))
                total = 0.0
    return out


def test_returns_match_a_brute_force_count_across_batch_boundaries():
    env = AxesEnv(batch_size=(6,), variant="hard", max_steps=7, seed=0)
    torch.manual_seed(0)
    rollout = env.rollout(60, break_when_any_done=False)  # [6, 60], episodes of <= 7 steps
    reward = rollout["next", "reward"].squeeze(-1)
    done = rollout["next", "done"].squeeze(-1)
    expected = _reference_returns(reward, done)
    tracker = EpisodeReturns(window=10**9)
    for chunk in rollout.split(11, dim=1):  # uneven batches: episodes straddle them
        tracker.update(chunk)
    got = tracker.returns()
    # same multiset (the tracker orders by end time, the reference by env)
    assert len(got) == len(expected) > 20
    assert sorted(got) == pytest.approx(sorted(r for _, r in expected), abs=1e-9)


def test_window_keeps_only_recent_episodes():
    reward = torch.ones(1, 10, 1)
    done = torch.zeros(1, 10, 1, dtype=torch.bool)
    done[0, 1] = done[0, 8] = True  # episodes of 2 and 7 steps, ending at frames 2 and 9
    batch = TensorDict({"next": {"reward": reward, "done": done}}, batch_size=[1, 10])
    tracker = EpisodeReturns(window=5)  # frames 6..10 only
    tracker.update(batch)
    assert tracker.returns() == [7.0]
    assert math.isnan(EpisodeReturns(window=3).mean())


def test_state_dict_round_trip_continues_the_running_sums():
    env = AxesEnv(batch_size=(4,), variant="hard", max_steps=9, seed=1)
    torch.manual_seed(1)
    rollout = env.rollout(40, break_when_any_done=False)
    first, second = rollout[:, :17], rollout[:, 17:]
    whole = EpisodeReturns(window=10**9)
    whole.update(first)
    whole.update(second)
    part = EpisodeReturns(window=10**9)
    part.update(first)
    resumed = EpisodeReturns(window=10**9)
    resumed.load_state_dict(part.state_dict())
    resumed.update(second)
    assert resumed.returns() == whole.returns()


def test_rejects_a_non_positive_window():
    with pytest.raises(ValueError, match="window must be a positive integer"):
        EpisodeReturns(window=0)
