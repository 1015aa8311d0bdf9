"""Fault-tolerant environments: rebuild a simulator that crashes or hangs, keep collecting.

A ViZDoom process killed by the OS, a MuJoCo instability that raises, or a game that
stops answering would otherwise end a multi-hour run. :class:`RestartingEnv` wraps the
*factory* of an env: when ``step`` or ``reset`` raises (or, with ``step_timeout``, takes
longer than that), it closes the broken env, builds a new one, resets it and reports the
interrupted step as a truncated transition flagged ``"env_restarted"``, so the collector
simply starts a new episode. The training loop drops flagged transitions from the replay
buffer (their next observation belongs to the new episode) and counts them.
"""

from __future__ import annotations

import concurrent.futures
import logging
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical
from torchrl.envs import EnvBase

from torchrl_sosf._compat import inner_step
from torchrl_sosf._validation import check_int

__all__ = ["RestartingEnv", "EnvHangError", "RESTART_KEY"]

RESTART_KEY = "env_restarted"
_log = logging.getLogger(__name__)


class EnvHangError(TimeoutError):
    """A ``step`` / ``reset`` of the wrapped env took longer than ``step_timeout``.

    :class:`RestartingEnv` restarts the env on it; past ``max_restarts`` it is re-raised
    as the cause of a ``RuntimeError``.

    Examples:
        >>> import time
        >>> from torchrl_sosf.envs import AxesEnv
        >>> class StuckAxes(AxesEnv):  # a simulator whose step stops answering
        ...     def _step(self, tensordict):
        ...         time.sleep(2.0)
        ...         return super()._step(tensordict)
        >>> env = RestartingEnv(
        ...     lambda: StuckAxes(batch_size=(1,)), max_restarts=0, step_timeout=0.5
        ... )
        >>> env.rollout(2)
        Traceback (most recent call last):
        ...
        RuntimeError: the env crashed in step more than max_restarts=0 times; last error: EnvHangError(...)
        >>> env.close()
    """


class RestartingEnv(EnvBase):
    """Runs ``env_fn()``; rebuilds it from ``env_fn`` when it crashes or hangs.

    Args:
        env_fn (callable): builds the env (picklable if used in worker processes).
        max_restarts (int): restarts allowed over the wrapper's life; one more crash
            is re-raised (a simulator that cannot start is a real error). Defaults to 100.
        step_timeout (float, optional): seconds a ``step`` / ``reset`` may take before it
            counts as hung. The call then runs in a watchdog thread; on timeout the env is
            closed (for ViZDoom this kills the game process, which unblocks the call) and
            rebuilt. ``None`` (default): no thread, no timeout.
        exceptions (tuple of exception types): what counts as a crash. Defaults to
            ``(Exception,)``; ``KeyboardInterrupt`` is never caught.

    The spec is the wrapped env's plus a boolean ``"env_restarted"`` observation, ``True``
    only on the transition interrupted by a restart (reward 0, ``done`` and ``truncated``
    set, next observation = the new env's first one). :attr:`restarts` counts restarts;
    each is logged with the error.

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = RestartingEnv(lambda: AxesEnv(batch_size=(2,), seed=0))
        >>> td = env.rollout(3)
        >>> td["next", "env_restarted"].any().item(), env.restarts
        (False, 0)
    """

    def __init__(
        self,
        env_fn: Callable[[], EnvBase],
        *,
        max_restarts: int = 100,
        step_timeout: float | None = None,
        exceptions: tuple[type[BaseException], ...] = (Exception,),
    ) -> None:
        max_restarts = check_int("max_restarts", max_restarts, 0)
        if step_timeout is not None and not step_timeout > 0:
            raise ValueError(f"step_timeout must be > 0 seconds or None, got {step_timeout!r}")
        env = env_fn()
        super().__init__(device=env.device, batch_size=env.batch_size)
        self.env_fn = env_fn
        self.max_restarts = max_restarts
        self.step_timeout = step_timeout
        self.exceptions = tuple(exceptions)
        self.restarts = 0
        self._env = env
        self._seed: int | None = None
        self._pool = None
        self.full_action_spec = env.full_action_spec.clone()
        self.full_state_spec = env.full_state_spec.clone()
        self.full_reward_spec = env.full_reward_spec.clone()
        self.full_done_spec = env.full_done_spec.clone()
        self.full_observation_spec = env.full_observation_spec.clone()
        self.full_observation_spec[RESTART_KEY] = Categorical(
            2, shape=(*env.batch_size, 1), dtype=torch.bool, device=env.device
        )

    @property
    def base_env(self) -> EnvBase:
        """The env currently running (a new object after each restart)."""
        return self._env

    # ------------------------------------------------------------------ calls
    def _call(self, fn, *args):
        if self.step_timeout is None:
            return fn(*args)
        if self._pool is None:
            self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="env-watchdog")
        future = self._pool.submit(fn, *args)
        try:
            return future.result(timeout=self.step_timeout)
        except concurrent.futures.TimeoutError:
            # the hung call keeps its thread: leave it behind, closing the env unblocks it
            self._pool.shutdown(wait=False)
            self._pool = None
            raise EnvHangError(
                f"{type(self._env).__name__}.{fn.__name__} took more than {self.step_timeout} s"
            ) from None

    def _restart(self, err: BaseException, where: str) -> None:
        self.restarts += 1
        if self.restarts > self.max_restarts:
            raise RuntimeError(
                f"the env crashed in {where} more than max_restarts={self.max_restarts} times; "
                f"last error: {err!r}"
            ) from err
        _log.warning(
            "env %s crashed in %s (%r): restarting it (restart %d of at most %d)",
            type(self._env).__name__,
            where,
            err,
            self.restarts,
            self.max_restarts,
        )
        try:
            self._env.close()
        except Exception:  # already dead: nothing to close
            pass
        self._env = self.env_fn()
        if self._seed is not None:  # a new stream: do not replay the episodes of the first life
            self._env.set_seed(self._seed + 1_000_003 * self.restarts)

    def _flag(self, td: TensorDictBase, value: bool) -> TensorDictBase:
        td.set(
            RESTART_KEY,
            torch.full((*self.batch_size, 1), value, dtype=torch.bool, device=self.device),
        )
        return td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        while True:
            try:
                out = self._call(self._env.reset, tensordict)
                break
            except self.exceptions as err:
                self._restart(err, "reset")
                tensordict = None  # the new env resets as a whole
        return self._flag(out.exclude(*self._env.action_keys), False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        try:
            out = self._call(inner_step(self._env), tensordict)
        except self.exceptions as err:
            self._restart(err, "step")
            out = self._reset()
            for key in self.reward_keys:
                out.set(key, self.full_reward_spec[key].zero())
            for key in self.done_keys:
                leaf = key if isinstance(key, str) else key[-1]
                out.set(key, torch.full_like(out.get(key), leaf != "terminated"))
            return self._flag(out, True)
        return self._flag(out, False)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed
        self._env.set_seed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
        try:
            self._env.close()
        except Exception:
            if raise_if_closed:
                raise
        self.is_closed = True
