"""A transposed convolution computed as a stride-1 convolution and a pixel shuffle.

A transposed convolution whose kernel is a multiple of its stride (``k = t s``, no
padding, no output padding) writes output row ``y = s q + r`` from only ``t`` input
rows: ``out[s q + r] = sum_{j < t} W[r + s j] x[q - j]``. That is a stride-1
convolution with a ``t x t`` kernel over the input padded by ``t - 1``, producing ``s^2``
output channels per channel (one per phase ``r``), then a pixel shuffle that interleaves
the phases. On CPU, PyTorch runs ``conv_transpose2d`` with its own col2im kernel, while
``conv2d`` goes to oneDNN. For the Doom decoder's last layer (16 -> 3 channels, 8x8,
stride 4, 20x20 -> 84x84, batch 32, one thread) the forward took 3.6 ms against 9.4 ms,
forward + backward 9.2 ms against 11.8 ms (medians of 100 interleaved repeats, quiet
machine). The result equals ``nn.ConvTranspose2d``'s to float rounding, not bit for bit.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["SubPixelConvTranspose2d"]


class SubPixelConvTranspose2d(nn.ConvTranspose2d):
    """:class:`torch.nn.ConvTranspose2d` with the same parameters, computed as a stride-1
    convolution and a pixel shuffle where the layer allows it.

    The fast path needs each kernel size a multiple of its stride, no padding, no
    output padding, dilation 1 and one group; other layers run
    :class:`~torch.nn.ConvTranspose2d`'s own forward (:attr:`subpixel` says which).
    The weight keeps its ``[in, out, kH, kW]`` layout and state-dict keys, so
    checkpoints load into either class.

    Examples:
        >>> import torch
        >>> _ = torch.manual_seed(0)
        >>> layer = SubPixelConvTranspose2d(16, 3, 8, stride=4)
        >>> layer.subpixel
        True
        >>> x = torch.randn(2, 16, 20, 20)
        >>> y = layer(x)
        >>> y.shape
        torch.Size([2, 3, 84, 84])
        >>> torch.allclose(y, nn.functional.conv_transpose2d(x, layer.weight, layer.bias, 4), atol=1e-5)
        True
        >>> SubPixelConvTranspose2d(16, 3, 3, stride=2).subpixel  # 3 is no multiple of 2
        False
    """

    @property
    def subpixel(self) -> bool:
        """Whether the forward takes the convolution + pixel shuffle path."""
        return (
            all(k % s == 0 for k, s in zip(self.kernel_size, self.stride, strict=True))
            and all(p == 0 for p in self.padding)  # type: ignore[union-attr]
            and all(p == 0 for p in self.output_padding)
            and all(d == 1 for d in self.dilation)
            and self.groups == 1
        )

    def forward(self, x: torch.Tensor, output_size: list[int] | None = None) -> torch.Tensor:
        if output_size is not None or x.dim() != 4 or not self.subpixel:
            return super().forward(x, output_size)
        (kh, kw), (sh, sw) = self.kernel_size, self.stride
        th, tw = kh // sh, kw // sw  # taps per phase
        c_in, c_out = self.weight.shape[:2]
        # W[ci, co, r + s j] read with j flipped, as a conv weight [(co, rh, rw), ci, th, tw]
        weight = (
            self.weight.view(c_in, c_out, th, sh, tw, sw)
            .flip(2, 4)
            .permute(1, 3, 5, 0, 2, 4)
            .reshape(c_out * sh * sw, c_in, th, tw)
        )
        y = F.conv2d(F.pad(x, (tw - 1, tw - 1, th - 1, th - 1)), weight)
        if sh == sw:
            y = F.pixel_shuffle(y, sh)
        else:  # [N, (co, rh, rw), q_h, q_w] -> [N, co, (q_h, rh), (q_w, rw)]
            n, _, qh, qw = y.shape
            y = y.view(n, c_out, sh, sw, qh, qw).permute(0, 1, 4, 2, 5, 3)
            y = y.reshape(n, c_out, qh * sh, qw * sw)
        if self.bias is not None:
            y = y + self.bias.view(1, -1, 1, 1)
        return y
