"""The paper's pixel observation, made once: what it is (:class:`PixelStack`) and the
buffers that build it from raw screens, for one game or a batch (:class:`FramePipeline`).

Three envs give this observation: :func:`~torchrl_sosf.envs.doom.make_doom_env` with
TorchRL transforms (the reference: :meth:`PixelStack.transforms`), and
:class:`~torchrl_sosf.envs.doom.DoomStackEnv` (one game) and
:class:`~torchrl_sosf.envs.doom.DoomBatchEnv` (``N`` games) with a
:class:`FramePipeline`, which resizes with the reference's kernel (bit for bit the same
values, tested on seeded rollouts).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torchrl.data import Bounded
from torchrl.envs.transforms import CatFrames, ToTensorImage, Transform

from torchrl_sosf._compat import bilinear_aa_resize_into
from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.doom.transforms import TorchResize

__all__ = ["PixelStack", "FramePipeline"]

_DTYPES = (torch.float32, torch.uint8)


class PixelStack:
    """The observation: the last ``frame_stack`` screens, each resized to ``size``,
    channels first, stacked oldest first along the channels: ``(3 * frame_stack, h, w)``.

    ``uint8`` in ``[0, 255]`` or ``float32`` = ``uint8 / 255`` (as ``ToTensorImage``). At
    a reset the first screen fills the stack (as ``CatFrames``). The arguments are checked
    here, once for every env that makes the observation.

    Args:
        frame_stack (int): frames stacked. Default 4.
        size: output side, or ``(width, height)``. Default 84.
        resize_mode, antialias: see :class:`~torchrl_sosf.envs.doom.TorchResize`.
            Default bilinear with antialiasing.
        pixels_dtype: ``torch.float32`` (default, in ``[0, 1]``) or ``torch.uint8``.

    Attributes:
        resize: the :class:`~torchrl_sosf.envs.doom.TorchResize` of one ``uint8 (H, W, 3)``
            screen (its kernel is the one every env resizes with).

    Examples:
        >>> import torch
        >>> stack = PixelStack(size=(84, 64), pixels_dtype=torch.uint8)
        >>> stack.width, stack.height, stack.observation_spec().shape
        (84, 64, torch.Size([12, 64, 84]))
        >>> [type(t).__name__ for t in stack.transforms()]  # make_doom_env's pixel part
        ['TorchResize', 'ToTensorImage', 'CatFrames']
        >>> PixelStack(pixels_dtype=torch.float16)
        Traceback (most recent call last):
        ...
        ValueError: pixels_dtype must be one of (torch.float32, torch.uint8); got torch.float16
    """

    def __init__(
        self,
        frame_stack: int = 4,
        size: int | tuple[int, int] = 84,
        resize_mode: str = "bilinear",
        antialias: bool = True,
        pixels_dtype: torch.dtype = torch.float32,
    ):
        self.frame_stack = check_int("frame_stack", frame_stack, 1)
        if pixels_dtype not in _DTYPES:
            raise ValueError(
                f"pixels_dtype must be one of (torch.float32, torch.uint8); got {pixels_dtype!r}"
            )
        self.pixels_dtype = pixels_dtype
        w, h = tuple(size) if isinstance(size, (list, tuple)) else (size, size)
        self.resize = TorchResize(w, h, mode=resize_mode, antialias=antialias, layout="HWC")
        self.width, self.height = self.resize.w, self.resize.h
        self.resize_mode, self.antialias = self.resize.mode, self.resize.antialias

    def transforms(self, resize_uint8: bool = True) -> list[Transform]:
        """The observation as TorchRL transforms of a ``"pixels"`` screen (new instances):
        ``TorchResize`` -> ``ToTensorImage`` -> ``CatFrames``, or with
        ``resize_uint8=False`` the float image resized (``ToTensorImage`` first; ``float32``
        pixels only)."""
        if self.pixels_dtype == torch.uint8:  # permute only
            to_tensor = ToTensorImage(from_int=False, in_keys=["pixels"], dtype=torch.uint8)
        else:
            to_tensor = ToTensorImage(in_keys=["pixels"], dtype=torch.float32)
        resize = TorchResize(
            self.width,
            self.height,
            mode=self.resize_mode,
            antialias=self.antialias,
            layout="HWC" if resize_uint8 else "CHW",
            in_keys=["pixels"],
        )
        return [
            *((resize, to_tensor) if resize_uint8 else (to_tensor, resize)),
            CatFrames(N=self.frame_stack, dim=-3, in_keys=["pixels"]),
        ]

    def observation_spec(self, device: torch.device | str = "cpu") -> Bounded:
        """The spec of one game's observation (the one ``transforms()`` make from a
        ``uint8`` screen)."""
        # domain "discrete" also for float pixels: the spec ToTensorImage makes from uint8
        return Bounded(
            low=0,
            high=255 if self.pixels_dtype == torch.uint8 else 1.0,
            shape=(3 * self.frame_stack, self.height, self.width),
            dtype=self.pixels_dtype,
            device=device,
            domain="discrete",
        )

    def __repr__(self) -> str:
        dtype = str(self.pixels_dtype).replace("torch.", "")
        return f"{self.frame_stack}x{self.width}x{self.height} {dtype}"


class FramePipeline:
    """The frame stacks of ``num_games`` games, built from their raw screens.

    Each game's stack lives in ``2 * frame_stack`` slots of one buffer where every frame
    is written twice, so the current stack is one contiguous window (one copy per step);
    one slot pointer serves every game. :meth:`push` resizes every game's new screen (one
    kernel call for the batch with the default bilinear + antialias; a gather of source
    pixels for ``"nearest"``; else :attr:`PixelStack.resize` per screen), :meth:`reset`
    fills some games' stacks with one screen, :meth:`observation` gives the stacks.

    Args:
        stack (PixelStack): the observation.
        source_size: ``(height, width)`` of the screens.
        num_games (int): games. Default 1.

    Examples:
        >>> import numpy as np, torch
        >>> pipe = FramePipeline(PixelStack(size=2, pixels_dtype=torch.uint8), (4, 4))
        >>> screens = np.full((1, 4, 4, 3), 10, dtype=np.uint8)
        >>> pipe.reset(screens)
        >>> pipe.push(screens + 1)
        >>> pipe.observation()[0, :, 0, 0].tolist()  # 4 frames, oldest first, RGB each
        [10, 10, 10, 10, 10, 10, 10, 10, 10, 11, 11, 11]
    """

    def __init__(self, stack: PixelStack, source_size: tuple[int, int], num_games: int = 1):
        self.stack = stack
        self.num_games = check_int("num_games", num_games, 1)
        n, h, w = stack.frame_stack, stack.height, stack.width
        src_h, src_w = source_size
        self._hw = [h, w]
        self._small = torch.zeros(self.num_games, 3, h, w, dtype=torch.uint8)  # resized
        self._small_np = self._small.numpy()
        self._frames = torch.zeros(self.num_games, 2 * n, 3, h, w, dtype=torch.uint8)
        self._slot = [0]  # slot of the newest frame; a list: EnvBase.__setattr__ is slow
        r = stack.resize
        # bilinear + antialias: F.interpolate's kernel itself, written into the buffer
        self._direct = r.mode == "bilinear" and r.antialias and (src_h, src_w) != (h, w)
        self._take: np.ndarray | None = None
        if r.mode in ("nearest", "nearest-exact"):
            # Nearest picks one source pixel per output pixel: find which by resizing an
            # image of its own flat indices with the reference transform, then gather
            # with np.take (same result, no interpolation call per step).
            src = torch.arange(src_h * src_w * 3, dtype=torch.float64)
            picked = r._apply_transform(src.view(src_h, src_w, 3))
            self._take = picked.permute(2, 0, 1).reshape(-1).to(torch.int64).numpy()

    def _resize(self, screens: np.ndarray, games: Sequence[int] | None) -> torch.Tensor:
        """``uint8 (len(games), 3, h, w)``: the screens of ``games`` (default all) resized."""
        count = self.num_games if games is None else len(games)
        out = self._small[:count]
        if self._direct:  # F.interpolate's kernel, on channels-last views, batched
            src = screens if games is None else screens[list(games)]
            bilinear_aa_resize_into(torch.from_numpy(src).permute(0, 3, 1, 2), self._hw, out=out)
            return out
        for j, i in enumerate(range(count) if games is None else games):
            if self._take is not None:
                np.take(screens[i].reshape(-1), self._take, out=self._small_np[j].reshape(-1))
            else:
                resized = self.stack.resize._apply_transform(torch.from_numpy(screens[i]))
                out[j].copy_(resized.permute(2, 0, 1))
        return out

    def reset(self, screens: np.ndarray, games: Sequence[int] | None = None) -> None:
        """Fills the stacks of ``games`` (default all) with their screen.

        Args:
            screens: ``uint8 (num_games, H, W, 3)``, every game's screen (only those of
                ``games`` are read).
            games: indices of the games to reset. Default: all.
        """
        if games is not None and not len(games):
            return
        small = self._resize(screens, games).unsqueeze(1)
        if games is None:
            self._frames.copy_(small.expand_as(self._frames))
        else:
            self._frames[torch.as_tensor(games)] = small.expand(
                -1, self._frames.shape[1], -1, -1, -1
            )

    def push(self, screens: np.ndarray) -> None:
        """Adds every game's new screen, ``uint8 (num_games, H, W, 3)``, to its stack."""
        n = self.stack.frame_stack
        k = (self._slot[0] + 1) % n
        self._slot[0] = k
        small = self._resize(screens, None)
        self._frames[:, k].copy_(small)
        self._frames[:, k + n].copy_(small)

    def observation(self) -> torch.Tensor:
        """Every game's stack, oldest frame first: ``(num_games, 3 * frame_stack, h, w)``,
        a new tensor (``uint8``, or ``float32`` = ``uint8 / 255``)."""
        n, k = self.stack.frame_stack, self._slot[0]
        window = self._frames[:, k + 1 : k + 1 + n].reshape(self.num_games, -1, *self._hw)
        if self.stack.pixels_dtype == torch.uint8:
            return window.clone(memory_format=torch.contiguous_format)
        return window.div(255)  # as ToTensorImage: a new float32 tensor
