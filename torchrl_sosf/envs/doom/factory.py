"""``make_doom_env``: DoomEnv with the paper's observation stack."""

from __future__ import annotations

import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.transforms import RewardSum, StepCounter

from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.doom.env import DoomEnv
from torchrl_sosf.envs.doom.frames import PixelStack
from torchrl_sosf.envs.doom.stacked import DoomStackEnv

__all__ = ["make_doom_env"]


def make_doom_env(
    scenario: str = "four_rooms",
    *,
    max_steps: int = 500,
    frame_stack: int = 4,
    size: int | tuple[int, int] = 84,
    resize_mode: str = "bilinear",
    antialias: bool = True,
    resize_uint8: bool = True,
    pixels_dtype: torch.dtype = torch.float32,
    reward_sum: bool = True,
    fast: bool = False,
    **env_kwargs,
) -> TransformedEnv | DoomStackEnv:
    """A :class:`~torchrl_sosf.envs.doom.DoomEnv` with the paper's pixel pipeline.

    Transforms, in order (1-3 are :meth:`PixelStack.transforms
    <torchrl_sosf.envs.doom.frames.PixelStack.transforms>`, the observation's definition
    that ``DoomStackEnv`` and ``DoomBatchEnv`` build too):

    1. ``TorchResize(size, layout="HWC")``: the raw ``uint8 (120, 160, 3)`` screen
       -> ``uint8 (84, 84, 3)`` (``F.interpolate``, bilinear with antialiasing, no
       torchvision);
    2. ``ToTensorImage``: -> ``float32 (3, 84, 84)`` in ``[0, 1]`` (channels first;
       with ``pixels_dtype=torch.uint8`` it only permutes: ``uint8 (3, 84, 84)``);
    3. ``CatFrames(N=frame_stack, dim=-3)``: the last 4 RGB frames stacked along the
       channels, ``(3 * 4, 84, 84) = (12, 84, 84)``, oldest first; at reset the first
       frame is repeated;
    4. ``StepCounter(max_steps)``: ``"step_count"`` and ``truncated`` after ``max_steps``;
    5. ``RewardSum``: ``"episode_reward"`` (if ``reward_sum``).

    Args:
        scenario: passed to :class:`DoomEnv` (``"four_rooms"`` or a ``.wad`` path).
        max_steps: agent steps before truncation. Default 500 (2,500 tics, ~71 s).
        frame_stack: frames stacked. Default 4.
        size: output side (or ``(width, height)``). Default 84.
        resize_mode: see :class:`TorchResize`.
        antialias: see :class:`TorchResize`.
        resize_uint8: resize the ``uint8`` frame before ``ToTensorImage`` (default,
            ~3x cheaper: PyTorch's channels-last ``uint8`` bilinear kernel). ``False``
            converts to float first and resizes the float image (``ToTensorImage``
            then ``TorchResize``); the two differ only by the ``uint8`` rounding of
            the resized frame (at most 1/255 per pixel).
        pixels_dtype: ``torch.float32`` (default, in ``[0, 1]``) or ``torch.uint8``
            (``[0, 255]``, 4x less memory in a replay buffer, ~100 us/step cheaper;
            divide by 255 in the model). ``uint8`` needs ``resize_uint8=True``.
        reward_sum: add ``RewardSum``. Default ``True``.
        fast: return a :class:`~torchrl_sosf.envs.doom.DoomStackEnv` instead, which
            builds the same observation (same keys, specs and values, bit for bit)
            inside the env, without TorchRL transforms: 1.6-2x the steps/s. The
            training builder uses it. It has no ``base_env`` and needs
            ``resize_uint8=True``. Default ``False`` (the transform stack, the
            reference).
        **env_kwargs: passed to :class:`DoomEnv` (``map_name``, ``goal``, ``seed``...).

    Examples:
        >>> env = make_doom_env(max_steps=10, seed=0)
        >>> td = env.rollout(3)
        >>> td["pixels"].shape, td["pixels"].dtype  # 4 stacked RGB frames, channels first
        (torch.Size([3, 12, 84, 84]), torch.float32)
        >>> td["next", "step_count"][-1].item()
        3
        >>> env.close()
    """
    max_steps = check_int("max_steps", max_steps, 1)
    stack = PixelStack(frame_stack, size, resize_mode, antialias, pixels_dtype)
    if pixels_dtype == torch.uint8 and not resize_uint8:
        raise ValueError("pixels_dtype=torch.uint8 needs resize_uint8=True")
    if fast:
        if not resize_uint8:
            raise ValueError("fast=True needs resize_uint8=True (the uint8 resize)")
        return DoomStackEnv(
            scenario,
            max_steps=max_steps,
            frame_stack=frame_stack,
            size=size,
            resize_mode=resize_mode,
            antialias=antialias,
            pixels_dtype=pixels_dtype,
            reward_sum=reward_sum,
            **env_kwargs,
        )
    base = DoomEnv(scenario, **env_kwargs)
    transforms = [*stack.transforms(resize_uint8), StepCounter(max_steps=max_steps)]
    if reward_sum:
        transforms.append(RewardSum())
    return TransformedEnv(base, Compose(*transforms))
