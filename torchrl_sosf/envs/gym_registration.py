"""Gymnasium registration of the paper's environments.

Users of other libraries (Stable-Baselines3, CleanRL, ...) can ``gymnasium.make``
the environments. :class:`GymnasiumWrapper` turns one unbatched TorchRL env into a
``gymnasium.Env``: numpy observations, a ``Discrete`` action space (the one-hot /
categorical action is built from the integer), ``(obs, reward, terminated,
truncated, info)`` steps, and ``reset(seed=...)`` re-seeding the TorchRL env.

Registered ids (namespace ``torchrl_sosf``):

======================================  ===========================================
id                                      environment
======================================  ===========================================
``torchrl_sosf/AxesEasy-v0``            ``AxesEnv(variant="easy")``, Box(13)
``torchrl_sosf/AxesHard-v0``            ``AxesEnv(variant="hard")``, Box(4)
``torchrl_sosf/ReacherEasy-v0``         ``ReacherEnv(variant="easy")`` (extra ``reacher``)
``torchrl_sosf/ReacherHard-v0``         ``ReacherEnv(variant="hard")`` (extra ``reacher``)
``torchrl_sosf/Doom-v0``                ``DoomEnv()`` RGB pixels (extra ``doom``)
======================================  ===========================================

Keyword arguments of ``gymnasium.make`` go to the TorchRL env (e.g. ``goals="test"``).
The ids are registered when :mod:`torchrl_sosf.envs` is imported, so
``gymnasium.make("torchrl_sosf.envs:torchrl_sosf/AxesHard-v0")`` works from a fresh
interpreter (Gymnasium imports the module before the ``:``). Reacher and Doom are
registered only when their extras are installed.

Examples:
    >>> import gymnasium as gym
    >>> import torchrl_sosf.envs  # registers the ids
    >>> env = gym.make("torchrl_sosf/AxesHard-v0", goals="test")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype, env.action_space
    ((4,), dtype('float32'), Discrete(4))
    >>> obs, reward, terminated, truncated, info = env.step(3)  # "right"
    >>> bool(reward <= 0), sorted(info)
    (True, ['elapsed_steps', 'goal_id', 'position', 'task_id'])
    >>> env.close()
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torchrl.data import Categorical, OneHot
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp

__all__ = ["GymnasiumWrapper", "make_gym_env", "register_envs", "ENV_IDS"]

NAMESPACE = "torchrl_sosf"
_DONE_KEYS = ("done", "terminated", "truncated", "reward")


def _box(spec) -> spaces.Box:
    dtype = np.dtype(str(spec.dtype).replace("torch.", ""))
    low, high = -np.inf, np.inf
    if hasattr(spec.space, "low"):
        low = spec.space.low.cpu().numpy().astype(dtype)
        high = spec.space.high.cpu().numpy().astype(dtype)
    if np.issubdtype(dtype, np.integer):  # e.g. uint8 pixels without explicit bounds
        info = np.iinfo(dtype)
        low = info.min if np.isscalar(low) else low
        high = info.max if np.isscalar(high) else high
    return spaces.Box(low=low, high=high, shape=tuple(spec.shape), dtype=dtype)


class GymnasiumWrapper(gym.Env):
    """A ``gymnasium.Env`` over one unbatched TorchRL environment.

    Args:
        env_fn: builds the TorchRL env (``batch_size=()``), called once here with
            ``**env_kwargs``.
        observation_key: the entry returned as the observation. Default
            ``"observation"``.
        **env_kwargs: passed to ``env_fn``.

    Every other non-done entry of the TorchRL step (e.g. Axes' ``position`` and
    ``goal_id``) is returned in ``info`` as numpy. ``reset(seed=s)`` calls the TorchRL
    env's ``set_seed(s)``, so two resets with the same seed give the same state.

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = GymnasiumWrapper(AxesEnv, variant="easy")
        >>> obs, info = env.reset(seed=1)
        >>> obs.shape, env.observation_space.shape
        ((13,), (13,))
        >>> obs, reward, terminated, truncated, info = env.step(0)
        >>> bool(np.isclose(reward, -obs[8]))  # easy: obs[8] is the distance to the goal
        True
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        env_fn: Callable[..., EnvBase],
        observation_key: str = "observation",
        **env_kwargs: Any,
    ) -> None:
        env = env_fn(**env_kwargs)
        if tuple(env.batch_size) != ():
            raise ValueError(
                f"batch_size must be () for a Gymnasium env, got {tuple(env.batch_size)}"
            )
        if observation_key not in env.observation_spec.keys():
            raise ValueError(
                f"observation_key must be one of {sorted(env.observation_spec.keys())}, "
                f"got {observation_key!r}"
            )
        self.env = env
        self.observation_key = observation_key
        action_spec = env.action_spec
        if isinstance(action_spec, OneHot):
            self._one_hot = True
            n = action_spec.space.n
        elif isinstance(action_spec, Categorical):
            self._one_hot = False
            n = action_spec.space.n
        else:
            raise ValueError(
                f"action_spec must be OneHot or Categorical, got {type(action_spec).__name__}"
            )
        self.action_space = spaces.Discrete(n)
        self.observation_space = _box(env.observation_spec[observation_key])
        self._td = None

    def _split(self, td) -> tuple[np.ndarray, dict[str, Any]]:
        obs = td.get(self.observation_key).cpu().numpy().copy()  # users keep what we return
        info = {
            k: td.get(k).cpu().numpy().copy()
            for k in td.keys()
            if isinstance(k, str) and k != self.observation_key and k not in _DONE_KEYS
        }
        return obs, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(seed)
        self._td = self.env.reset()
        return self._split(self._td)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in {self.action_space}, got {action!r}")
        a = torch.as_tensor(int(action), device=self.env.device)
        if self._one_hot:
            a = torch.nn.functional.one_hot(a, self.action_space.n).bool()
        td = self.env.step(self._td.set("action", a))
        nxt = td.get("next")
        obs, info = self._split(nxt)
        reward = float(nxt.get("reward").item())
        terminated = bool(nxt.get("terminated").item())
        truncated = bool(nxt.get("truncated").item())
        self._td = step_mdp(td)
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        if not getattr(self.env, "is_closed", True):
            self.env.close()
        super().close()


def _axes(**kwargs: Any) -> EnvBase:
    from torchrl_sosf.envs.axes import AxesEnv

    return AxesEnv(**kwargs)


def _reacher(**kwargs: Any) -> EnvBase:
    from torchrl_sosf.envs.reacher import ReacherEnv

    return ReacherEnv(**kwargs)


def _doom(**kwargs: Any) -> EnvBase:
    from torchrl_sosf.envs.doom import DoomEnv

    return DoomEnv(**kwargs)


def make_gym_env(factory: str, observation_key: str = "observation", **kwargs: Any):
    """Entry point of the registered ids: ``factory`` is ``"axes"``, ``"reacher"`` or
    ``"doom"``, ``kwargs`` go to the TorchRL env.

    Examples:
        >>> make_gym_env("axes", variant="hard").observation_space.shape
        (4,)
    """
    factories = {"axes": _axes, "reacher": _reacher, "doom": _doom}
    if factory not in factories:
        raise ValueError(f"factory must be one of {tuple(factories)}, got {factory!r}")
    return GymnasiumWrapper(factories[factory], observation_key=observation_key, **kwargs)


# id -> (factory, default kwargs, extra module that must be importable or None)
_SPECS: dict[str, tuple[str, dict[str, Any], str | None]] = {
    "AxesEasy-v0": ("axes", {"variant": "easy"}, None),
    "AxesHard-v0": ("axes", {"variant": "hard"}, None),
    "ReacherEasy-v0": ("reacher", {"variant": "easy"}, "metaworld"),
    "ReacherHard-v0": ("reacher", {"variant": "hard"}, "metaworld"),
    "Doom-v0": ("doom", {"observation_key": "pixels"}, "vizdoom"),
}
ENV_IDS: tuple[str, ...] = tuple(f"{NAMESPACE}/{name}" for name in _SPECS)


def register_envs() -> list[str]:
    """Registers the ids whose dependencies are installed; returns them.

    Idempotent: ids already in Gymnasium's registry are left as they are.

    Examples:
        >>> "torchrl_sosf/AxesHard-v0" in register_envs()
        True
    """
    registered = []
    for name, (factory, kwargs, extra) in _SPECS.items():
        env_id = f"{NAMESPACE}/{name}"
        if extra is not None and importlib.util.find_spec(extra) is None:
            continue
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="torchrl_sosf.envs.gym_registration:make_gym_env",
                kwargs={"factory": factory, **kwargs},
                disable_env_checker=True,  # the wrapper is checked in the test suite
            )
        registered.append(env_id)
    return registered
