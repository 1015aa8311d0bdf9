"""Per-episode returns of a batched collector's output.

The paper reports Reacher (and Doom) scores as returns: the sum of the rewards of an
episode, averaged over the episodes that ended in the last 1000 steps. A TorchRL
collector hands out ``[num_envs, T]`` batches whose episodes straddle batch
boundaries, so :class:`EpisodeReturns` keeps one running sum per env across batches.
It also records how each episode ended: by ``terminated`` (in Axes, Reacher and Doom the
goal was reached) or by truncation (time limit), for the goal-reached rate.
(docs/concepts.md says why this is not TorchRL's ``RewardSum``.)
"""

from __future__ import annotations

import collections
import math

import torch
from tensordict import TensorDictBase

__all__ = ["EpisodeReturns"]


class EpisodeReturns:
    """Running per-env sums of reward; the returns of the episodes that ended recently,
    and the fraction of them that ended by ``terminated`` (goal reached).

    Args:
        window: a return counts for :meth:`mean` if its episode ended within the last
            ``window`` frames (all envs together), like the per-step reward window.
        warmup: :meth:`mean` and :meth:`goal_rate` stay ``nan`` for the first ``warmup``
            frames. Pass the time limit times the number of envs: before every env has run
            one time limit's worth of steps, only the episodes that ended early (at the
            goal) can have ended, and a rate of them alone reads 1.0.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> tracker = EpisodeReturns(window=1000)
        >>> reward = torch.tensor([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]).unsqueeze(-1)
        >>> done = torch.tensor([[False, True, False], [False, False, False]]).unsqueeze(-1)
        >>> batch = TensorDict({"next": {"reward": reward, "done": done}}, batch_size=[2, 3])
        >>> tracker.update(batch)
        >>> tracker.mean()  # env 0 finished an episode of two steps
        2.0
        >>> tracker.update(batch)  # env 0: 1 + 1 + 1 (carried over), then 1 + 1 + 1 ...
        >>> tracker.returns()
        [2.0, 3.0]
        >>> math.isnan(tracker.goal_rate())  # the batch has no ("next", "terminated")
        True
        >>> terminated = torch.tensor([[False, True, False], [False, False, False]]).unsqueeze(-1)
        >>> batch["next", "terminated"] = terminated  # env 0 reached its goal ...
        >>> tracker.update(batch)
        >>> tracker.update(batch.set(("next", "terminated"), torch.zeros_like(terminated)))
        >>> tracker.goal_rate()  # ... then was truncated: one of the two episodes known
        0.5
        >>> at_goal = TensorDict(
        ...     {"next": {"reward": reward, "done": done, "terminated": done}}, batch_size=[2, 3]
        ... )
        >>> early = EpisodeReturns(window=1000, warmup=2 * 4)  # two envs, time limit 4 steps
        >>> early.update(at_goal)  # 3 steps of each: only an episode at the goal can have ended
        >>> early.returns(), math.isnan(early.goal_rate())
        ([2.0], True)
        >>> early.update(at_goal)  # 6 steps of each: a timed-out episode would have ended too
        >>> early.goal_rate()
        1.0
    """

    def __init__(self, window: int = 1000, warmup: int = 0) -> None:
        if window <= 0:
            raise ValueError(f"window must be a positive integer, got {window!r}")
        if warmup < 0:
            raise ValueError(f"warmup must be a non-negative integer, got {warmup!r}")
        self.window = window
        self.warmup = warmup
        self._running: torch.Tensor | None = None
        self._frames = 0
        # (frame count when the episode ended, its return, ended by `terminated`: True,
        # False, or None when the batch had no terminated key), oldest first
        self._ended: collections.deque[tuple[int, float, bool | None]] = collections.deque()

    def update(self, batch: TensorDictBase) -> None:
        """Adds a collector batch of shape ``[num_envs, T]`` (or ``[T]`` for one env)."""
        reward = batch.get(("next", "reward"))
        done = batch.get(("next", "done"))
        terminated = batch.get(("next", "terminated"), None)
        if terminated is None:
            terminated = torch.zeros_like(done)
            known = None
        else:
            known = True
        if reward.shape[-1] == 1:
            reward, done, terminated = reward.squeeze(-1), done.squeeze(-1), terminated.squeeze(-1)
        if reward.dim() == 1:
            reward, done, terminated = (
                reward.unsqueeze(0),
                done.unsqueeze(0),
                terminated.unsqueeze(0),
            )
        reward = reward.detach().to("cpu", torch.float64)
        done, terminated = done.to("cpu"), terminated.to("cpu")
        num_envs, steps = reward.shape
        if self._running is None or self._running.shape[0] != num_envs:
            self._running = torch.zeros(num_envs, dtype=torch.float64)
        for t in range(steps):  # T is short (frames_per_batch / num_envs)
            self._running += reward[:, t]
            ended = done[:, t].nonzero().flatten()
            frame = self._frames + (t + 1) * num_envs
            for i in ended.tolist():
                goal = None if known is None else bool(terminated[i, t])
                self._ended.append((frame, float(self._running[i]), goal))
            self._running[ended] = 0.0
        self._frames += num_envs * steps
        while self._ended and self._ended[0][0] <= self._frames - self.window:
            self._ended.popleft()

    def returns(self) -> list[float]:
        """Returns of the episodes that ended within the last ``window`` frames."""
        return [r for _, r, _ in self._ended]

    def mean(self) -> float:
        """Their mean; ``nan`` while no episode ended in the window (or in the warmup)."""
        if self._frames < self.warmup:
            return math.nan
        values = self.returns()
        return sum(values) / len(values) if values else math.nan

    def goal_rate(self) -> float:
        """The fraction of those episodes that ended by ``terminated`` (goal reached)
        rather than truncation; ``nan`` while none ended (or none had the key), and in
        the warmup."""
        if self._frames < self.warmup:
            return math.nan
        goals = [g for _, _, g in self._ended if g is not None]
        return sum(goals) / len(goals) if goals else math.nan

    def state_dict(self) -> dict:
        """What a checkpoint needs to continue the running sums exactly."""
        return {
            "running": None if self._running is None else self._running.clone(),
            "frames": self._frames,
            "ended": list(self._ended),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`'s output."""
        self._running = None if state["running"] is None else state["running"].clone()
        self._frames = int(state["frames"])
        # (frame, return) pairs from checkpoints written before the goal flag existed
        self._ended = collections.deque(
            (int(e[0]), float(e[1]), None if len(e) < 3 or e[2] is None else bool(e[2]))
            for e in state["ended"]
        )
