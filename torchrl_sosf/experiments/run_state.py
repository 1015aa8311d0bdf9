"""What a run carries from batch to batch, each part with ``state_dict``/``load_state_dict``.

* :class:`RunState`: counters, the evaluation/checkpoint schedule, the score window and
  the episode trackers (checkpointed as ``"resume"``);
* :class:`RNGState`: the global torch generator and the pure-torch envs' generators;
* :class:`CollectorState`: the single collector's mid-episode state (see
  :func:`torchrl_sosf._compat.collector_trajectory_state`).

:class:`~torchrl_sosf.experiments.checkpoint.RunCheckpoint` names them beside the model,
loss, optimisers, ... so a checkpoint is one call.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import torch

from torchrl_sosf._compat import collector_trajectory_state, load_collector_trajectory_state
from torchrl_sosf.experiments.episodes import EpisodeReturns

__all__ = ["RunState", "RNGState", "CollectorState"]


class RunState:
    """Counters, schedule and score trackers of a run.

    Args:
        metric_window: the score window, in steps of all envs together (``metric_window``).
        num_envs: envs per batch: episodes are tracked over ``metric_window`` steps of each.
        eval_interval: frames between greedy evaluations (0: only at the end).
        checkpoint_interval: frames between checkpoints.
        max_steps: the episodes' time limit (``env.max_steps``): the episode measures stay
            ``nan`` until each env has run that many steps (``EpisodeReturns``'s ``warmup``).

    Examples:
        >>> state = RunState(metric_window=3, num_envs=2, eval_interval=0, checkpoint_interval=64)
        >>> state.window.extend([-1.0, -2.0, -3.0, -4.0])
        >>> state.frames, state.score(), state.next_eval
        (0, -3.0, inf)
        >>> copy = RunState(metric_window=3, num_envs=2, eval_interval=0, checkpoint_interval=64)
        >>> copy.load_state_dict(state.state_dict())
        >>> list(copy.window), copy.next_ckpt
        ([-2.0, -3.0, -4.0], 64)
    """

    def __init__(
        self,
        *,
        metric_window: int,
        num_envs: int,
        eval_interval: int,
        checkpoint_interval: int,
        max_steps: int = 0,
    ) -> None:
        self.frames = self.updates = 0
        self.skipped = 0  # batches skipped for a non-finite loss or gradient
        self.restarted = 0  # transitions cut by an env restart
        self.metrics_rows = 0  # rows of metrics.csv this state covers
        self.next_eval = eval_interval if eval_interval else math.inf
        self.next_ckpt = checkpoint_interval
        self.eval_score = self.eval_return = self.eval_goal = math.nan
        self.eval_frames = math.nan  # frames at the latest evaluation
        self.window: collections.deque[float] = collections.deque(maxlen=metric_window)
        # episodes that ended in the last `metric_window` steps of each env: a window of
        # `metric_window` frames would often hold none when the envs truncate in lockstep
        self.episodes = EpisodeReturns(metric_window * num_envs, warmup=max_steps * num_envs)

    def score(self) -> float:
        """Mean reward per step over the window (``nan`` before the first step)."""
        return sum(self.window) / len(self.window) if self.window else math.nan

    def state_dict(self) -> dict[str, Any]:
        """The counters (``frames``/``updates`` are also the checkpoint's top-level keys)."""
        return {
            "frames": self.frames,
            "updates": self.updates,
            "window": list(self.window),
            "next_eval": self.next_eval,
            "next_ckpt": self.next_ckpt,
            "eval_score": self.eval_score,
            "eval_return": self.eval_return,
            "eval_goal_reached": self.eval_goal,
            "eval_frames": self.eval_frames,
            "episodes": self.episodes.state_dict(),
            "nonfinite_skipped": self.skipped,
            "restarted_transitions": self.restarted,
            "metrics_rows": self.metrics_rows,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`'s output (keys added later default to ``nan``)."""
        self.frames, self.updates = state["frames"], state["updates"]
        self.window.clear()
        self.window.extend(state["window"])
        self.next_eval, self.next_ckpt = state["next_eval"], state["next_ckpt"]
        self.eval_score = state["eval_score"]
        self.eval_return = state.get("eval_return", math.nan)
        self.eval_goal = state.get("eval_goal_reached", math.nan)
        self.eval_frames = state.get("eval_frames", math.nan)  # absent before session 8
        if state.get("episodes") is not None:
            self.episodes.load_state_dict(state["episodes"])
        self.skipped, self.restarted = state["nonfinite_skipped"], state["restarted_transitions"]
        self.metrics_rows = state["metrics_rows"]


def _generator(env) -> torch.Generator | None:
    """The torch.Generator of a pure-torch env (Axes), whose state a checkpoint can hold."""
    # the env's own attribute only: batched envs forward getattr to their (maybe closed) workers
    rng = vars(env).get("rng") if env is not None else None
    return rng if isinstance(rng, torch.Generator) else None


class RNGState:
    """The global torch RNG and the generators of the pure-torch envs among ``envs``.

    Loading sets the global RNG last: register this component after every other one, so
    that nothing draws from it between the restore and the first batch.

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = AxesEnv(batch_size=(2,), seed=0)
        >>> rng = RNGState(env=env, eval_env=None)
        >>> saved = rng.state_dict()
        >>> a = torch.rand(2), env.rollout(3)["next", "observation"]
        >>> rng.load_state_dict(saved)
        >>> b = torch.rand(2), env.rollout(3)["next", "observation"]
        >>> torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
        True
    """

    def __init__(self, **envs) -> None:
        self.envs = envs

    def state_dict(self) -> dict[str, Any]:
        """``{"torch_rng", "<name>_rng" for each env}`` (``None`` for non-torch envs)."""
        state = {"torch_rng": torch.get_rng_state()}
        for name, env in self.envs.items():
            rng = _generator(env)
            state[f"{name}_rng"] = None if rng is None else rng.get_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores the envs' generators, then the global one."""
        for name, env in self.envs.items():
            rng = _generator(env)
            if rng is not None and state.get(f"{name}_rng") is not None:
                rng.set_state(state[f"{name}_rng"])
        torch.set_rng_state(state["torch_rng"])  # last: nothing may draw from it after this


class CollectorState:
    """The single collector's mid-episode state, when it is the whole env state.

    It is for pure-torch envs (Axes: every state key is in the tensordict, the generator
    is checkpointed by :class:`RNGState`); simulators restart their episodes on resume,
    so for them (and for multi-process collectors) nothing is saved. A finished run that
    is resumed (no collector) keeps what it had loaded.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = AxesEnv(batch_size=(2,), seed=0)
        >>> collector = Collector(env, None, frames_per_batch=4, total_frames=8)
        >>> sorted(CollectorState(collector, env).state_dict())
        ['carrier', 'traj_pool']
        >>> CollectorState(None, None).state_dict()
        {'carrier': None, 'traj_pool': None}
        >>> collector.shutdown()
    """

    def __init__(self, collector, env) -> None:
        self.collector = collector
        # exact only for the in-process collector of a pure-torch env
        self.exact = collector is not None and env is not None and _generator(env) is not None
        self._loaded: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        """``{"carrier", "traj_pool"}`` (both ``None`` when there is nothing exact to save).

        Raises ``RuntimeError`` once the collector is shut down (its shutdown drops the
        carrier): a checkpoint then would restart every episode on resume.
        """
        if self.exact and getattr(self.collector, "closed", False):
            raise RuntimeError(
                "checkpoint: the collector is shut down, its mid-episode state is gone; "
                "save the checkpoint before collector.shutdown()"
            )
        state = collector_trajectory_state(self.collector) if self.exact else None
        if state is None and self._loaded is not None and self._loaded.get("carrier") is not None:
            state = self._loaded  # finished run resumed: keep what it had
        return state if state is not None else {"carrier": None, "traj_pool": None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continues the saved episodes (only where :meth:`state_dict` would save them)."""
        self._loaded = state
        if self.exact and state.get("carrier") is not None:
            load_collector_trajectory_state(self.collector, state)
