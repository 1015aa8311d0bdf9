"""``DoomBatchEnv``: several ViZDoom games stepped in one ``EnvBase._step``.

TorchRL's per-step machinery (``EnvBase.step``, ``step_mdp``, ``maybe_reset``, the
TensorDict of the output) costs about as much as one engine step, whatever the batch
size. A :class:`~torchrl.envs.SerialEnv` of ``N`` games pays it ``N + 1`` times per
step; this env pays it once: its ``_step`` plays the ``N`` games (at once, in threads:
each engine is its own process and ViZDoom releases the GIL while it waits on it),
resizes their ``N`` frames in one kernel call and writes one batched TensorDict.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_sosf._compat import native_frame_skip, new_tensordict
from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.complete_output import CompleteOutputMixin
from torchrl_sosf.envs.doom.frames import FramePipeline
from torchrl_sosf.envs.doom.stacked import DoomStackEnv

__all__ = ["DoomBatchEnv"]


@native_frame_skip  # each game repeats its action itself
class DoomBatchEnv(CompleteOutputMixin, EnvBase):
    """``num_envs`` :class:`DoomStackEnv` games as one env of batch size ``[num_envs]``.

    Game ``i`` is a ``DoomStackEnv(scenario, seed=seed + i, **kwargs)``: the same
    observations (``"pixels"``, ``"position"``), reward, done flags, ``"step_count"``
    and ``"episode_reward"`` as that env, stacked along a leading batch dimension
    (tested: a seeded rollout equals ``num_envs`` separate ``DoomStackEnv`` rollouts
    bit for bit, resets included). The specs are game 0's, expanded to the batch.

    A step plays every game's action (:meth:`DoomEnv.play`, ``threads`` games at once),
    then pushes the ``num_envs`` new screens through one
    :class:`~torchrl_sosf.envs.doom.frames.FramePipeline` of ``num_envs`` games
    (``DoomStackEnv``'s, batched: one call of the resize kernel for all games with
    bilinear + antialias, one buffer of ``num_envs x 2 * frame_stack`` slots, one slot
    pointer) and writes one TensorDict.

    Resets follow TorchRL's batched contract: ``reset()`` starts a new episode in
    every game; ``reset(td)`` with a ``"_reset"`` mask of shape ``[num_envs, 1]``
    only in the games it marks (what ``step_and_maybe_reset``, ``rollout`` and the
    collectors send when some games end). The entries of the games not reset are
    ignored by TorchRL (``_update_during_reset`` keeps their current values).

    A ``step`` on a game whose episode is over raises ``RuntimeError`` (as
    ``DoomEnv``). ``close()`` closes every game.

    Args:
        num_envs (int): games in the batch, >= 1.
        scenario: see :class:`~torchrl_sosf.envs.doom.DoomEnv`.

    Keyword Args:
        seed (int, optional): game ``i`` is seeded with ``seed + i``; ``set_seed(s)``
            re-seeds game ``i`` with ``s + i``. Default: drawn from torch's RNG.
        threads (int, optional): games played at once, each step and reset, by a pool of
            this many threads, ``1 <= threads <= num_envs`` (every game keeps its own engine
            and random state, so the outputs do not depend on it; tested). ``1``: one
            after the other, no pool.
            Default: one per game, at most the CPUs this process may run on.
        device: device of the outputs (the games run on the CPU). Default ``"cpu"``.
        **kwargs: the other :class:`DoomStackEnv` arguments (``max_steps``,
            ``frame_stack``, ``size``, ``pixels_dtype``, ...), the same for every game.

    Examples:
        >>> import torch
        >>> env = DoomBatchEnv(2, seed=0, max_steps=5, pixels_dtype=torch.uint8)
        >>> env.batch_size, env.reset()["pixels"].shape
        (torch.Size([2]), torch.Size([2, 12, 84, 84]))
        >>> td = env.rollout(6, break_when_any_done=False)  # truncated at 5, then reset
        >>> td["next", "step_count"].squeeze(-1).tolist()
        [[1, 2, 3, 4, 5, 1], [1, 2, 3, 4, 5, 1]]
        >>> env.close()
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int,
        scenario="four_rooms",
        *,
        seed: int | None = None,
        threads: int | None = None,
        device: torch.device | str = "cpu",
        **kwargs,
    ):
        num_envs = check_int("num_envs", num_envs, 1)
        if threads is None:
            threads = min(num_envs, len(os.sched_getaffinity(0)))
        threads = check_int("threads", threads, 1, num_envs)
        if "device" in kwargs:  # pragma: no cover - caught by the signature
            raise ValueError("device is the batch's, not the games'")
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item()) % (2**62)
        games: list[DoomStackEnv] = []
        try:
            for i in range(num_envs):
                games.append(DoomStackEnv(scenario, seed=seed + i, **kwargs))
        except BaseException:
            for g in games:
                g.close()
            raise
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.__dict__["games"] = games  # a plain list: kept out of EnvBase's attributes
        g = games[0]
        self.num_envs, self.threads = num_envs, threads
        # made on first use (not in __init__: an env built before a fork keeps no threads)
        self.__dict__["_pool"] = None
        self.max_steps, self.frame_stack = g.max_steps, g.frame_stack
        self.pixels_dtype, self.reward_sum = g.pixels_dtype, g.reward_sum
        self.return_position = g.return_position
        self.categorical_action_encoding = g.categorical_action_encoding
        shape = self.batch_size
        self.full_observation_spec = g.full_observation_spec.expand(shape).clone().to(device)
        self.full_action_spec = g.full_action_spec.expand(shape).clone().to(device)
        self.full_reward_spec = g.full_reward_spec.expand(shape).clone().to(device)
        self.full_done_spec = g.full_done_spec.expand(shape).clone().to(device)
        self.full_state_spec = g.full_state_spec.expand(shape).clone().to(device)
        # the screens of the batch (channels last, as ViZDoom gives them), and their stacks
        self._raw_np = np.zeros((num_envs, g.height, g.width, 3), dtype=np.uint8)
        self._pipeline = FramePipeline(g.pixel_stack, (g.height, g.width), num_envs)
        self._position = np.zeros((num_envs, 3), dtype=np.float32)
        self.set_seed(seed)

    def _finish(self, out: dict) -> TensorDictBase:
        td = new_tensordict(out, batch_size=self.batch_size, device=torch.device("cpu"))
        if self.device.type != "cpu":
            td = td.to(self.device, non_blocking=True)
        return td

    # ---- the games, at once -----------------------------------------------------------
    def _map(self, fn, *args):
        """``[fn(*a) for a in zip(*args)]``, ``self.threads`` calls at once."""
        if self.threads == 1:
            return list(map(fn, *args))
        pool = self.__dict__["_pool"]
        if pool is None:
            pool = ThreadPoolExecutor(self.threads, thread_name_prefix="doom-batch")
            self.__dict__["_pool"] = pool
        return list(pool.map(fn, *args))  # re-raises a game's error here

    # ---- reset / step ------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            index = list(range(self.num_envs))
        else:
            index = mask.reshape(self.num_envs, -1).any(-1).nonzero().squeeze(-1).tolist()
        starts = self._map(lambda i: self.games[i].start_episode(), index)
        for i, (frame, variables) in zip(index, starts):
            self._raw_np[i] = frame
            self._position[i] = variables[:3]
        self._pipeline.reset(self._raw_np, None if mask is None else index)
        b = self.num_envs
        count = None if tensordict is None else tensordict.get("step_count", None)
        count = torch.zeros(b, 1, dtype=torch.int64) if count is None else count.cpu().clone()
        count[index] = 0
        out = {"pixels": self._pipeline.observation()}
        if self.return_position:
            out["position"] = torch.from_numpy(self._position.copy())
        false = torch.zeros(b, 1, dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        out["step_count"] = count
        if self.reward_sum:
            total = None if tensordict is None else tensordict.get("episode_reward", None)
            total = torch.zeros(b, 1) if total is None else total.cpu().clone()
            total[index] = 0.0
            out["episode_reward"] = total
        return self._finish(out)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if self.categorical_action_encoding:
            indices = action.reshape(self.num_envs).tolist()
        else:
            indices = [_one_hot_index(row) for row in action.tolist()]
        count = tensordict.get("step_count", None)
        if count is None:  # as DoomStackEnv
            raise KeyError("DoomBatchEnv.step needs 'step_count' in its input (see state_spec)")
        b = self.num_envs
        rewards = np.empty((b, 1), dtype=np.float32)
        terminated = np.empty((b, 1), dtype=np.bool_)
        plays = self._map(lambda game, a: game.play(int(a)), self.games, indices)
        for i, (frame, variables, reward, term) in enumerate(plays):
            self._raw_np[i] = frame
            self._position[i] = variables[:3]
            rewards[i, 0] = reward
            terminated[i, 0] = term
        self._pipeline.push(self._raw_np)
        out = {"pixels": self._pipeline.observation()}
        if self.return_position:
            out["position"] = torch.from_numpy(self._position.copy())
        count = count.cpu() + 1
        truncated = count >= self.max_steps
        term = torch.from_numpy(terminated)
        reward = torch.from_numpy(rewards)
        out.update(reward=reward, done=term | truncated, terminated=term, truncated=truncated)
        out["step_count"] = count
        if self.reward_sum:
            total = tensordict.get("episode_reward", None)
            total = torch.zeros(b, 1) if total is None else total.cpu()
            out["episode_reward"] = total + reward  # float32 + float32, as RewardSum
        return self._finish(out)

    # ---- the spawn curriculum ------------------------------------------------------------
    @property
    def max_goal_distance(self) -> float | None:
        """The goal's largest spawn distance from the agent (``None``: no limit)."""
        return self.games[0].max_goal_distance

    def set_max_goal_distance(self, distance: float | None) -> None:
        """:meth:`DoomEnv.set_max_goal_distance` of every game (from each one's next reset)."""
        for game in self.games:
            game.set_max_goal_distance(distance)

    # ---- seeding, closing ------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item()) % (2**62)
        for i, game in enumerate(self.games):
            game.set_seed(seed + i, static_seed=True)

    def close(self, *, raise_if_closed: bool = True) -> None:
        pool = self.__dict__.get("_pool")
        if pool is not None:  # no wait: a hung game's thread must not block the restart
            pool.shutdown(wait=False, cancel_futures=True)
            self.__dict__["_pool"] = None
        errors = []
        for game in self.__dict__.get("games", ()):
            try:
                game.close(raise_if_closed=False)
            except Exception as err:  # close the others anyway
                errors.append(err)
        super().close(raise_if_closed=raise_if_closed)
        if errors:
            raise errors[0]

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, threads={self.threads}, "
            f"game={self.games[0]!r})"
        )


def _one_hot_index(row: list) -> int:
    """The action of a one-hot row, as :class:`DoomEnv` reads it (first 1, else argmax)."""
    try:
        return row.index(1)
    except ValueError:
        return int(np.argmax(row))
