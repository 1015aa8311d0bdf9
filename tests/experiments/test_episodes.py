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


def test_goal_rate_matches_a_brute_force_count_across_batch_boundaries():
    # short episodes on the easy variant: some reach the goal (terminated), others time out
    num_envs, steps = 64, 50
    env = AxesEnv(batch_size=(num_envs,), variant="easy", max_steps=6, seed=2)
    torch.manual_seed(2)
    rollout = env.rollout(steps, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    terminated = rollout["next", "terminated"].squeeze(-1)
    ends = [(i, t) for i in range(done.shape[0]) for t in range(done.shape[1]) if done[i, t]]
    goals = [bool(terminated[i, t]) for i, t in ends]
    assert 0 < sum(goals) < len(goals)  # both endings occur: the rate is not trivially 0 or 1
    tracker = EpisodeReturns(window=10**9)
    for chunk in rollout.split(7, dim=1):
        tracker.update(chunk)
    assert tracker.goal_rate() == sum(goals) / len(goals)
    # the window: only the episodes that ended in the last 10 steps of each env
    recent = EpisodeReturns(window=10 * num_envs)
    for chunk in rollout.split(7, dim=1):
        recent.update(chunk)
    late = [g for (i, t), g in zip(ends, goals) if t >= steps - 10]
    assert len(late) < len(goals)
    assert recent.goal_rate() == sum(late) / len(late)


def test_goal_rate_state_dict_round_trip_and_old_checkpoints():
    env = AxesEnv(batch_size=(64,), variant="easy", max_steps=6, seed=3)
    torch.manual_seed(3)
    rollout = env.rollout(30, break_when_any_done=False)
    whole = EpisodeReturns(window=10**9)
    whole.update(rollout)
    resumed = EpisodeReturns(window=10**9)
    resumed.load_state_dict(whole.state_dict())
    assert resumed.goal_rate() == whole.goal_rate() and not math.isnan(whole.goal_rate())
    old = whole.state_dict()
    old["ended"] = [(f, r) for f, r, _ in old["ended"]]  # written before the goal flag
    legacy = EpisodeReturns(window=10**9)
    legacy.load_state_dict(old)
    assert legacy.returns() == whole.returns() and math.isnan(legacy.goal_rate())
