"""``DoomStackEnv``: DoomEnv that emits the paper's stacked 84x84 observation itself.

The reference pipeline (:func:`~torchrl_sosf.envs.doom.make_doom_env` with
``fast=False``) builds the observation with five TorchRL transforms. Each costs
TorchRL's per-step bookkeeping (0.4-0.6 ms per step together, several times the
engine's own step); the image work itself is a resize and a copy. This env does that
work inside its own ``_step``/``_reset``, with the same kernels, so its output equals
the reference's (tested bit for bit on seeded episodes).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded

from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.complete_output import CompleteOutputMixin
from torchrl_sosf.envs.doom.env import DoomEnv, _make_td
from torchrl_sosf.envs.doom.frames import FramePipeline, PixelStack

__all__ = ["DoomStackEnv"]

_INT64_MAX = torch.iinfo(torch.int64).max


class DoomStackEnv(CompleteOutputMixin, DoomEnv):
    """:class:`DoomEnv` with the observation stack of ``make_doom_env`` built in.

    Gives the same data as ``make_doom_env(fast=False)``, i.e. ``DoomEnv`` +
    ``TorchResize`` -> ``ToTensorImage`` -> ``CatFrames`` -> ``StepCounter`` ->
    ``RewardSum``, with the same keys, specs and values:

    * ``"pixels"``: the last ``frame_stack`` frames, each resized to ``size`` by
      :class:`~torchrl_sosf.envs.doom.TorchResize`'s kernel (the same
      ``F.interpolate`` call on the same ``uint8`` frame, so the same bytes),
      channels first and stacked oldest first: ``(3 * frame_stack, h, w)``. At reset
      the first frame fills the stack (as ``CatFrames`` does). ``uint8`` in
      ``[0, 255]`` or ``float32`` = ``uint8 / 255`` (as ``ToTensorImage``).
    * ``"step_count"`` (``int64 (1,)``): 0 at reset, +1 per step; ``truncated`` (and
      ``done``) once it reaches ``max_steps`` (as ``StepCounter``).
    * ``"episode_reward"`` (``float32 (1,)``, with ``reward_sum``): the return so far,
      0 at reset (as ``RewardSum``).

    As the transforms do, a step reads ``"step_count"`` (required) and
    ``"episode_reward"`` (0 if missing) from its input; both are in the state spec,
    so rollouts, collectors and batched envs carry them. The frames go through a
    :class:`~torchrl_sosf.envs.doom.frames.FramePipeline` of one game (a preallocated
    buffer where the current stack is one contiguous window: one copy per step); the
    observation's definition is :attr:`pixel_stack`, a
    :class:`~torchrl_sosf.envs.doom.frames.PixelStack`, the one ``make_doom_env``'s
    transforms and :class:`~torchrl_sosf.envs.doom.DoomBatchEnv` use too. EnvBase's
    output post-processing (reward reshape, done completion) is skipped: this env
    writes every entry with its final shape (``test_stack_proc_data_is_noop``).

    Args:
        scenario: see :class:`DoomEnv`.

    Keyword Args:
        max_steps (int): steps before truncation. Default 500.
        frame_stack (int): frames stacked. Default 4.
        size: output side, or ``(width, height)``. Default 84.
        resize_mode, antialias: see :class:`~torchrl_sosf.envs.doom.TorchResize`.
            Default bilinear with antialiasing.
        pixels_dtype: ``torch.float32`` (default, in ``[0, 1]``) or ``torch.uint8``.
        reward_sum (bool): write ``"episode_reward"``. Default ``True``.
        **kwargs: the other :class:`DoomEnv` arguments.

    Examples:
        >>> import torch
        >>> env = DoomStackEnv(seed=0, pixels_dtype=torch.uint8)
        >>> td = env.reset()
        >>> td["pixels"].shape, td["pixels"].dtype
        (torch.Size([12, 84, 84]), torch.uint8)
        >>> td = env.rollout(3)
        >>> td["next", "step_count"].squeeze(-1).tolist()
        [1, 2, 3]
        >>> env.close()
    """

    def __init__(
        self,
        scenario="four_rooms",
        *,
        max_steps: int = 500,
        frame_stack: int = 4,
        size: int | tuple[int, int] = 84,
        resize_mode: str = "bilinear",
        antialias: bool = True,
        pixels_dtype: torch.dtype = torch.float32,
        reward_sum: bool = True,
        **kwargs,
    ):
        max_steps = check_int("max_steps", max_steps, 1)
        # checked before the engine starts
        self.pixel_stack = PixelStack(frame_stack, size, resize_mode, antialias, pixels_dtype)
        self.max_steps = max_steps
        self.frame_stack = self.pixel_stack.frame_stack
        self.pixels_dtype = pixels_dtype
        self.reward_sum = bool(reward_sum)
        super().__init__(scenario, **kwargs)
        self._pipeline = FramePipeline(self.pixel_stack, (self.height, self.width))
        self._zero_count = torch.zeros(1, dtype=torch.int64)
        self._zero_return = torch.zeros(1, dtype=torch.float32)

    # ---- specs ---------------------------------------------------------------
    def _make_specs(self) -> None:
        super()._make_specs()
        obs = self.observation_spec
        obs["pixels"] = self.pixel_stack.observation_spec(self.device)
        state = {
            "step_count": Bounded(
                low=0, high=_INT64_MAX, shape=(1,), dtype=torch.int64, device=self.device
            )
        }
        if self.reward_sum:
            state["episode_reward"] = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        for key, spec in state.items():
            obs[key] = spec
        self.state_spec = Composite({k: v.clone() for k, v in state.items()}, shape=())

    # ---- reset / step ----------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        frame, variables = self.start_episode()
        out = self._observation(frame, variables)
        self._pipeline.reset(frame[None])
        out["pixels"] = self._pipeline.observation()[0]
        false = torch.zeros(1, dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        out["step_count"] = self._zero_count.clone()
        if self.reward_sum:
            out["episode_reward"] = self._zero_return.clone()
        return self._finish(out)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        frame, variables, reward, terminated = self._advance(tensordict)
        out = self._observation(frame, variables)
        self._pipeline.push(frame[None])
        out["pixels"] = self._pipeline.observation()[0]
        # Scalars in numpy, then torch.from_numpy of fresh arrays: far cheaper than
        # torch ops on 1-element tensors, and each entry owns its memory.
        count = tensordict.get("step_count", None)
        if count is None:  # StepCounter fails too (None + 1)
            raise KeyError("DoomStackEnv.step needs 'step_count' in its input (see state_spec)")
        count = int(count) + 1
        truncated = count >= self.max_steps  # StepCounter: truncated at max_steps
        reward = np.float32(reward)
        out["reward"] = torch.from_numpy(np.array([reward]))
        out["done"] = torch.from_numpy(np.array([terminated or truncated]))
        out["terminated"] = torch.from_numpy(np.array([terminated]))
        out["truncated"] = torch.from_numpy(np.array([truncated]))
        out["step_count"] = torch.from_numpy(np.array([count], dtype=np.int64))
        if self.reward_sum:
            total = tensordict.get("episode_reward", None)  # 0 if missing, as RewardSum
            total = np.float32(0.0 if total is None else float(total))
            # float32 + float32, as RewardSum's tensor addition
            out["episode_reward"] = torch.from_numpy(np.array([total + reward]))
        return self._finish(out)

    def _finish(self, out: dict) -> TensorDictBase:
        td = _make_td(out, torch.device("cpu"))
        if self.device.type != "cpu":
            td = td.to(self.device, non_blocking=True)
        return td

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, stack={self.pixel_stack}, max_steps={self.max_steps})"
