"""Torch-only image transforms for the Doom pipeline (no torchvision needed)."""

from __future__ import annotations

from collections.abc import Sequence
from copy import copy

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import ObservationTransform

from torchrl_sosf._compat import missing_tolerance
from torchrl_sosf._validation import check_int

__all__ = ["TorchResize"]

_MODES = ("nearest", "nearest-exact", "bilinear", "bicubic", "area")


class TorchResize(ObservationTransform):
    """Resizes images with :func:`torch.nn.functional.interpolate` (no torchvision).

    A drop-in for :class:`torchrl.envs.transforms.Resize`, which needs torchvision.
    Works on float images (e.g. after :class:`~torchrl.envs.transforms.ToTensorImage`)
    and on ``uint8`` images, channels first ``(..., C, H, W)`` or, with
    ``layout="HWC"``, channels last ``(..., H, W, C)`` as environments emit them.
    Resizing the raw ``uint8`` HWC frame (before ``ToTensorImage``) is the fastest
    path on CPU: PyTorch has a dedicated channels-last ``uint8`` bilinear kernel,
    about 3x faster than float bilinear with antialiasing.

    Args:
        w (int): width of the output.
        h (int, optional): height of the output; defaults to ``w``.
        mode (str): interpolation mode, one of ``"nearest"``, ``"nearest-exact"``,
            ``"bilinear"`` (default), ``"bicubic"``, ``"area"``.
        antialias (bool): low-pass filter when downscaling (``bilinear`` and
            ``bicubic`` only), as torchvision's ``Resize`` does. Defaults to ``True``.
        layout (str): ``"CHW"`` (default, channels first) or ``"HWC"`` (channels last).

    Keyword Args:
        in_keys, out_keys: the image entries; default ``["pixels"]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = TorchResize(84)
        >>> td = TensorDict({"pixels": torch.rand(2, 3, 120, 160)}, [2])
        >>> t(td)["pixels"].shape
        torch.Size([2, 3, 84, 84])
    """

    def __init__(
        self,
        w: int,
        h: int | None = None,
        mode: str = "bilinear",
        antialias: bool = True,
        layout: str = "CHW",
        *,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ):
        if isinstance(w, (list, tuple)):
            w, h = w
        h = w if h is None else h
        w, h = check_int("w", w, 1), check_int("h", h, 1)
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}; got {mode!r}")
        if layout not in ("CHW", "HWC"):
            raise ValueError(f"layout must be one of ('CHW', 'HWC'); got {layout!r}")
        if in_keys is None:
            in_keys = ["pixels"]
        if out_keys is None:
            out_keys = copy(in_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.w = int(w)
        self.h = int(h)
        self.mode = mode
        self.antialias = bool(antialias) and mode in ("bilinear", "bicubic")
        self.layout = layout

    def _apply_transform(self, observation: torch.Tensor) -> torch.Tensor:
        hwc = self.layout == "HWC"
        if observation.ndim < 3:
            raise ValueError(
                f"TorchResize expects images shaped (..., {', '.join(self.layout)}); "
                f"got {tuple(observation.shape)}"
            )
        spatial = observation.shape[-3:-1] if hwc else observation.shape[-2:]
        if spatial == (self.h, self.w):
            return observation
        lead = observation.shape[:-3]
        x = observation.reshape(-1, *observation.shape[-3:])
        if hwc:
            x = x.permute(0, 3, 1, 2)  # a channels-last NCHW view, no copy
        y = self._interpolate(x)
        if hwc:
            y = y.permute(0, 2, 3, 1)
        return y.reshape(*lead, *y.shape[-3:])

    def _interpolate(self, x: torch.Tensor) -> torch.Tensor:
        dtype = x.dtype
        kwargs = {}
        if self.mode in ("bilinear", "bicubic"):
            kwargs = {"align_corners": False, "antialias": self.antialias}
        if not torch.is_floating_point(x) and self.mode not in ("nearest", "nearest-exact"):
            try:  # uint8 bilinear (+ antialias) has a fast CPU kernel
                y = F.interpolate(x, size=(self.h, self.w), mode=self.mode, **kwargs)
            except (RuntimeError, NotImplementedError):
                y = F.interpolate(x.float(), size=(self.h, self.w), mode=self.mode, **kwargs)
                y = y.round_()
                if dtype == torch.uint8:
                    y = y.clamp_(0, 255)
                y = y.to(dtype)
        else:
            y = F.interpolate(x, size=(self.h, self.w), mode=self.mode, **kwargs)
        return y

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        with missing_tolerance(self, True):
            tensordict_reset = self._call(tensordict_reset)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        if not isinstance(observation_spec, Composite):
            return self._resize_spec(observation_spec)
        keys = observation_spec.keys(True, True)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key in keys:
                observation_spec[out_key] = self._resize_spec(observation_spec[in_key])
        return observation_spec

    def _resize_spec(self, spec: TensorSpec) -> TensorSpec:
        if self.layout == "HWC":
            shape = torch.Size([*spec.shape[:-3], self.h, self.w, spec.shape[-1]])
        else:
            shape = torch.Size([*spec.shape[:-2], self.h, self.w])
        if isinstance(spec, Bounded) and self.mode != "bicubic":
            low = spec.space.low
            high = spec.space.high
            # Every mode but bicubic interpolates convexly, so the output stays in
            # [min(low), max(high)]; the bounds are broadcast to the new shape.
            return Bounded(
                low=low.min().expand(shape).clone(),
                high=high.max().expand(shape).clone(),
                shape=shape,
                dtype=spec.dtype,
                device=spec.device,
            )
        return Unbounded(shape=shape, dtype=spec.dtype, device=spec.device)

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(w={self.w}, h={self.h}, mode={self.mode!r}, "
            f"antialias={self.antialias}, layout={self.layout!r}, keys={self.in_keys})"
        )
