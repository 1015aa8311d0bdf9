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

from torchrl_sosf._compat import bilinear_aa_resize_into
from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.complete_output import CompleteOutputMixin
from torchrl_sosf.envs.doom.env import DoomEnv, _make_td
from torchrl_sosf.envs.doom.transforms import TorchResize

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
    so rollouts, collectors and batched envs carry them. The frames live in a preallocated
    buffer of ``2 * frame_stack`` slots where every frame is written twice, so the
    current stack is always one contiguous window: one copy per step. EnvBase's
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
        frame_stack = check_int("frame_stack", frame_stack, 1)
        if pixels_dtype not in (torch.float32, torch.uint8):
            raise ValueError(
                f"pixels_dtype must be one of (torch.float32, torch.uint8); got {pixels_dtype!r}"
            )
        w, h = tuple(size) if isinstance(size, (list, tuple)) else (size, size)
        # The reference transform (validates w, h, resize_mode), reused for its kernel.
        # Kept out of the module tree (not a submodule of the env): __dict__ directly.
        self.__dict__["_resize"] = TorchResize(
            w, h, mode=resize_mode, antialias=antialias, layout="HWC"
        )
        self.max_steps = max_steps
        self.frame_stack = frame_stack
        self.pixels_dtype = pixels_dtype
        self.reward_sum = bool(reward_sum)
        super().__init__(scenario, **kwargs)
        n = frame_stack
        self._frames = torch.zeros(2 * n, 3, h, w, dtype=torch.uint8)
        # The default (bilinear + antialias on uint8) calls F.interpolate's kernel
        # directly and writes into the buffer; other modes go through TorchResize.
        self._direct = (
            self._resize.mode == "bilinear"
            and self._resize.antialias
            and (self.height, self.width) != (h, w)
        )
        self._take = None
        if self._resize.mode in ("nearest", "nearest-exact"):
            # Nearest picks one source pixel per output pixel: find which by resizing an
            # image of its own flat indices with the reference transform, then gather
            # with np.take (same result, no interpolation call per step).
            src = torch.arange(self.height * self.width * 3, dtype=torch.float64)
            picked = self._resize._apply_transform(src.view(self.height, self.width, 3))
            self._take = picked.permute(2, 0, 1).reshape(-1).to(torch.int64).numpy()
        self._frames_np = self._frames.numpy()  # the same memory
        self._slot = [0]  # slot of the newest frame; a list: EnvBase.__setattr__ is slow
        self._zero_count = torch.zeros(1, dtype=torch.int64)
        self._zero_return = torch.zeros(1, dtype=torch.float32)

    # ---- specs ---------------------------------------------------------------
    def _make_specs(self) -> None:
        super()._make_specs()
        r = self._resize
        shape = (3 * self.frame_stack, r.h, r.w)
        high = 255 if self.pixels_dtype == torch.uint8 else 1.0
        obs = self.observation_spec
        # domain "discrete" also for float pixels: the spec ToTensorImage makes from uint8
        obs["pixels"] = Bounded(
            low=0,
            high=high,
            shape=shape,
            dtype=self.pixels_dtype,
            device=self.device,
            domain="discrete",
        )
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

    # ---- the frame stack -----------------------------------------------------------
    def _push(self, frame: np.ndarray, fill: bool = False) -> torch.Tensor:
        """Resizes ``frame`` into the buffer; the stack, oldest first, as a new tensor."""
        n = self.frame_stack
        frames = self._frames
        k = 0 if fill else (self._slot[0] + 1) % n
        self._slot[0] = k
        if self._take is not None:
            np.take(frame.reshape(-1), self._take, out=self._frames_np[k].reshape(-1))
        elif self._direct:  # F.interpolate's kernel, on the same channels-last view
            bilinear_aa_resize_into(
                torch.from_numpy(frame).permute(2, 0, 1).unsqueeze(0),
                [self._resize.h, self._resize.w],
                out=frames[k : k + 1],
            )
        else:
            resized = self._resize._apply_transform(torch.from_numpy(frame))
            frames[k].copy_(resized.permute(2, 0, 1))
        if fill:
            frames[1:].copy_(frames[:1].expand_as(frames[1:]))
        else:
            frames[k + n].copy_(frames[k])
        window = frames[k + 1 : k + 1 + n].view(-1, *frames.shape[-2:])
        if self.pixels_dtype == torch.uint8:
            return window.clone()
        return window.div(255)  # as ToTensorImage: a new float32 tensor

    # ---- reset / step ----------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        frame, variables = self._new_episode()
        out = self._observation(frame, variables)
        out["pixels"] = self._push(frame, fill=True)
        false = torch.zeros(1, dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        out["step_count"] = self._zero_count.clone()
        if self.reward_sum:
            out["episode_reward"] = self._zero_return.clone()
        return self._finish(out)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        frame, variables, reward, terminated = self._advance(tensordict)
        out = self._observation(frame, variables)
        out["pixels"] = self._push(frame)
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
        r = self._resize
        return (
            f"{super().__repr__()[:-1]}, stack={self.frame_stack}x{r.w}x{r.h} "
            f"{str(self.pixels_dtype).replace('torch.', '')}, max_steps={self.max_steps})"
        )
