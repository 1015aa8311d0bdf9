"""Pixel encoder / decoder of the paper's Doom models (Appendix D.3) and ``make_sf_conv``.

Appendix D.3 lists each convolution as ``(c, o, s)``: ``c`` input channels, ``o``
filters, ``s`` the filter (kernel) size. It gives no strides, paddings or
activations; the choices made here are:

* **input channels**: the paper's first layer reads ``3c`` (one RGB frame), but
  the agent sees 4 stacked RGB frames (App. C.3), so the first layer reads
  ``observation_shape[0] = 12`` channels;
* **strides** like the DQN encoder (Mnih et al., 2015): 4, 2, 1 for the 8x8, 4x4
  and 3x3 filters (``84 -> 20 -> 9 -> 7``), no padding, ReLU after every layer,
  then ``Linear(flat -> z)`` and the feature activation (ReLU);
* **decoder**: ``Linear(z -> C x h x w)`` seeds the first transposed convolution
  (``C`` = its input channels, 64 or 32), ReLU between layers and a linear output.
  The seed size ``h x w`` and the ``output_padding`` of each layer are solved
  backwards from the observation size, so the output is exactly the observation
  shape (``(12, 84, 84)``) for any image size;
* **reconstruction of all 12 channels**: the paper's last decoder layer has 3
  outputs (one RGB frame); here it has ``observation_shape[0] = 12``, so the
  reconstruction target of :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`
  stays the model's input (``"pixels"``) with no extra key.

``strides=(1, 1, 1)`` (and ``decoder_strides`` of 1) are the other reading of the
appendix: they reproduce the paper's 343M / 276M parameter counts much more closely
(see ``docs/envs/doom.md#training``).

Pixels may be ``float`` in ``[0, 1]`` or ``uint8`` in ``[0, 255]``
(``make_doom_env(pixels_dtype=torch.uint8)``): the encoder divides ``uint8`` input
by 255. The decoder always predicts ``[0, 1]`` pixels, so the loss must see float
pixels; :class:`PixelReplayTransform` converts them when a replay buffer is sampled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.transforms import Transform

from torchrl_sosf._validation import check_choice, check_int, check_ints
from torchrl_sosf.modules.feature_norm import FeatureNorm
from torchrl_sosf.modules.keys import SFKeys
from torchrl_sosf.modules.models import _activation, sf_operator_from_encoder
from torchrl_sosf.modules.subpixel import SubPixelConvTranspose2d
from torchrl_sosf.modules.value_operator import SFValueOperator

__all__ = [
    "CONV_PRESETS",
    "FRAME_CHANNELS",
    "RECONSTRUCT",
    "PixelEncoder",
    "PixelDecoder",
    "PixelReplayTransform",
    "make_sf_conv",
    "parameter_breakdown",
    "to_float_pixels",
]

RECONSTRUCT = ("stack", "newest")
"""What the decoder reconstructs: the whole frame stack, or its newest frame."""

FRAME_CHANNELS = 3
"""Channels of one frame (RGB); the newest frame is the last ``FRAME_CHANNELS`` of a stack."""

# Appendix D.3: (out_channels, kernel) of each layer; the input channels chain.
CONV_PRESETS: dict[str, dict] = {
    "linear": {
        "feature_dim": 512,
        "beta": 0.0,
        "encoder": ((32, 8), (64, 4), (64, 3)),
        "encoder_strides": (4, 2, 1),
        # the last layer's out channels are replaced by the observation channels
        "decoder": ((256, 4), (128, 4), (64, 4), (32, 4), (3, 3)),
        "decoder_strides": (1, 2, 2, 2, 1),
        "decoder_padding": (0, 1, 1, 1, 0),
    },
    "second_order": {
        "feature_dim": 256,
        "beta": 1.0,
        "encoder": ((16, 8), (32, 4)),
        "encoder_strides": (4, 2),
        "decoder": ((16, 4), (3, 8)),
        "decoder_strides": (2, 4),
        "decoder_padding": (0, 0),
    },
}


def to_float_pixels(x: torch.Tensor) -> torch.Tensor:
    """``uint8`` ``[0, 255]`` -> ``float32`` ``[0, 1]``; float tensors pass through.

    Examples:
        >>> to_float_pixels(torch.tensor([0, 51, 255], dtype=torch.uint8))
        tensor([0.0000, 0.2000, 1.0000])
        >>> x = torch.rand(3)
        >>> to_float_pixels(x) is x
        True
    """
    if x.dtype == torch.uint8:
        return x.to(torch.float32).div_(255.0)
    if not torch.is_floating_point(x):
        raise TypeError(f"pixels must be uint8 or floating point, got {x.dtype}")
    return x


_CHW = "(channels, height, width)"  # how the messages name an observation shape


def _check_bool(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False; got {value!r}")
    return value


def _conv_out(size: int, kernel: int, stride: int, padding: int = 0) -> int:
    return (size + 2 * padding - kernel) // stride + 1


class PixelEncoder(nn.Module):
    """``[..., C, H, W]`` pixels -> ``[..., z]`` features: convolutions, flatten, Linear
    (optionally a wide hidden layer before it).

    Args:
        observation_shape: ``(C, H, W)`` of one observation (``(12, 84, 84)``).
        feature_dim: ``z``.
        layers: ``(out_channels, kernel)`` per convolution (Appendix D.3).
        strides: one stride per convolution.
        activation: applied to ``phi`` (``"relu"``, ``"tanh"``, ``"elu"``, ``"none"``).
        channels_last: run the convolutions in the channels-last memory format
            (weights and activations; the input is permuted while still ``uint8``).
            The same maths, faster oneDNN kernels on CPU (~1.2-1.6x for the first
            layer), but another summation order: equal to the default to float
            rounding (~1e-6), not bit for bit. Default ``False``.
        phi_norm: a :class:`~torchrl_sosf.modules.FeatureNorm` after the activation
            (``"l2"``, ``"layer_norm"``; ``"none"``, the default, is the paper's).
        hidden_features: width of a hidden layer between the flattened convolutions
            and ``phi`` (``Linear -> hidden_activation``; a DQN's 256- or 512-unit
            layer, so that ``phi`` is a projection of a wide code rather than the first
            fully connected layer itself). ``0`` (default, the paper's): none.
        hidden_activation: that layer's non-linearity. Default ``"tanh"`` (as
            TorchRL's ``MLP``, the DQN control's head).

    Any number of leading batch dimensions is accepted; ``uint8`` input is divided by
    255. A wrong trailing shape raises a ``ValueError`` naming both shapes.

    Examples:
        >>> enc = PixelEncoder((12, 84, 84), 32, layers=((16, 8), (32, 4)), strides=(4, 2))
        >>> enc.conv_output_shape
        (32, 9, 9)
        >>> enc(torch.zeros(5, 2, 12, 84, 84, dtype=torch.uint8)).shape
        torch.Size([5, 2, 32])
    """

    def __init__(
        self,
        observation_shape: Sequence[int],
        feature_dim: int,
        *,
        layers: Sequence[tuple[int, int]],
        strides: Sequence[int],
        activation: str | None = "relu",
        channels_last: bool = False,
        phi_norm: str = "none",
        hidden_features: int = 0,
        hidden_activation: str = "tanh",
    ) -> None:
        super().__init__()
        self.observation_shape = check_ints(
            "observation_shape", observation_shape, 3, minimum=1, what=_CHW
        )
        z = check_int("feature_dim (z)", feature_dim, 1)
        strides = check_ints("strides", strides, len(layers), broadcast=True)
        self.channels_last = _check_bool("channels_last", channels_last)
        channels, h, w = self.observation_shape
        convs: list[nn.Module] = []
        for i, ((out_ch, kernel), stride) in enumerate(zip(layers, strides)):
            h_next, w_next = _conv_out(h, kernel, stride), _conv_out(w, kernel, stride)
            if h_next < 1 or w_next < 1:
                raise ValueError(
                    f"encoder layer {i} (kernel {kernel}, stride {stride}) does not fit its "
                    f"{h}x{w} input (observation_shape={self.observation_shape})"
                )
            convs += [nn.Conv2d(channels, out_ch, kernel, stride), nn.ReLU()]
            channels, h, w = out_ch, h_next, w_next
        self.conv = nn.Sequential(*convs)
        if self.channels_last:
            self.conv.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.conv_output_shape = (channels, h, w)
        flat = channels * h * w
        hidden_features = check_int("hidden_features", hidden_features, 0)
        self.hidden: nn.Module = nn.Identity()  # no parameters: the paper's state_dict keys
        if hidden_features:
            hidden_act = _activation(hidden_activation, "hidden_activation")
            self.hidden = nn.Sequential(
                nn.Linear(flat, hidden_features), *([hidden_act] if hidden_act else [])
            )
            flat = hidden_features
        self.hidden_width = flat  # the width encode() returns beside phi
        self.fc = nn.Linear(flat, z)
        act = _activation(activation, "encoder_activation")
        self.activation = act if act is not None else nn.Identity()
        # after the activation: bounds psi and Lambda (FeatureNorm); "none" is the paper's
        self.norm = FeatureNorm(phi_norm, z) if phi_norm != "none" else nn.Identity()

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.encode(pixels)[0]

    def encode(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``phi`` [..., z] and the layer before it, [..., hidden_features] (the
        flattened convolutions without a hidden layer): what
        ``SFValueOperator(head_input="hidden")``'s heads read."""
        if tuple(pixels.shape[-3:]) != self.observation_shape:
            raise ValueError(
                f"PixelEncoder expects pixels of shape [..., {', '.join(map(str, self.observation_shape))}], "
                f"got {tuple(pixels.shape)}"
            )
        lead = pixels.shape[:-3]
        x = pixels.reshape(-1, *self.observation_shape)
        if self.channels_last:  # permuted while still uint8 (4x fewer bytes to move)
            x = x.contiguous(memory_format=torch.channels_last)
        hidden = self.hidden(self.conv(to_float_pixels(x)).flatten(1))
        phi = self.norm(self.activation(self.fc(hidden)))
        return phi.reshape(*lead, -1), hidden.reshape(*lead, -1)


class PixelDecoder(nn.Module):
    """``[..., z]`` features -> ``[..., C, H, W]`` pixels: Linear seed, transposed convs.

    The seed size and each layer's ``output_padding`` are solved backwards from
    ``observation_shape``, so the output has exactly that shape. The last layer
    outputs ``observation_shape[0]`` channels (all stacked frames).

    Args:
        observation_shape: ``(C, H, W)`` to reconstruct.
        feature_dim: ``z``.
        in_channels: channels of the seed (input of the first transposed conv).
        layers: ``(out_channels, kernel)`` per transposed convolution; the last
            ``out_channels`` is replaced by ``C``.
        strides: one per layer.
        padding: one per layer.
        channels_last: run the transposed convolutions channels-last (see
            :class:`PixelEncoder`). Default ``False``.
        out_channels: channels of the output (``None``: ``C``, the whole stack; ``3``:
            one RGB frame, as the paper's last decoder layer). Default ``None``.
        subpixel: compute each transposed convolution whose kernel is a multiple of its
            stride as a stride-1 convolution and a pixel shuffle
            (:class:`~torchrl_sosf.modules.subpixel.SubPixelConvTranspose2d`: the same
            parameters, equal to float rounding; faster on CPU). Default ``False``.

    Examples:
        >>> dec = PixelDecoder((12, 84, 84), 32, in_channels=32, layers=((16, 4), (3, 8)),
        ...                    strides=(2, 4), padding=(0, 0))
        >>> dec.seed_shape
        (32, 9, 9)
        >>> dec(torch.zeros(3, 32)).shape
        torch.Size([3, 12, 84, 84])
    """

    def __init__(
        self,
        observation_shape: Sequence[int],
        feature_dim: int,
        *,
        in_channels: int,
        layers: Sequence[tuple[int, int]],
        strides: Sequence[int],
        padding: Sequence[int] | int = 0,
        channels_last: bool = False,
        out_channels: int | None = None,
        subpixel: bool = False,
    ) -> None:
        super().__init__()
        self.channels_last = _check_bool("channels_last", channels_last)
        deconv = (
            SubPixelConvTranspose2d if _check_bool("subpixel", subpixel) else nn.ConvTranspose2d
        )
        observation_shape = check_ints(
            "observation_shape", observation_shape, 3, minimum=1, what=_CHW
        )
        if out_channels is not None:  # e.g. 3: the newest RGB frame of the stack
            out_channels = check_int("decoder out_channels", out_channels, 1)
            observation_shape = (out_channels, *observation_shape[1:])
        self.observation_shape = observation_shape
        z = check_int("feature_dim (z)", feature_dim, 1)
        in_channels = check_int("decoder in_channels", in_channels, 1)
        n = len(layers)
        strides = check_ints("decoder_strides", strides, n, broadcast=True)
        padding = check_ints("decoder_padding", padding, n, broadcast=True)
        out_ch, out_h, out_w = self.observation_shape
        # backwards: out = (in - 1) * s - 2 p + k + op, 0 <= op < s
        sizes = [(out_h, out_w)]
        pads_out: list[tuple[int, int]] = []
        for i in reversed(range(n)):
            kernel, stride, pad = layers[i][1], strides[i], padding[i]
            h, w = sizes[0]
            dims = []
            for size in (h, w):
                rest = size + 2 * pad - kernel
                if rest < 0:
                    raise ValueError(
                        f"decoder layer {i} (kernel {kernel}, stride {stride}, padding {pad}) "
                        f"cannot produce a {h}x{w} output (observation_shape={self.observation_shape})"
                    )
                dims.append((rest // stride + 1, rest % stride))
            sizes.insert(0, (dims[0][0], dims[1][0]))
            pads_out.insert(0, (dims[0][1], dims[1][1]))
        self.seed_shape = (in_channels, *sizes[0])
        self.fc = nn.Linear(z, math.prod(self.seed_shape))
        blocks: list[nn.Module] = []
        channels = in_channels
        for i, (((out, kernel), stride), pad) in enumerate(zip(zip(layers, strides), padding)):
            last = i == n - 1
            out = out_ch if last else out
            blocks.append(
                deconv(channels, out, kernel, stride, padding=pad, output_padding=pads_out[i])
            )
            if not last:
                blocks.append(nn.ReLU())
            channels = out
        self.deconv = nn.Sequential(nn.ReLU(), *blocks)
        if self.channels_last:
            self.deconv.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        lead = phi.shape[:-1]
        x = self.fc(phi).reshape(-1, *self.seed_shape)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = self.deconv(x)
        if tuple(x.shape[-3:]) != self.observation_shape:  # pragma: no cover - solved above
            raise RuntimeError(
                f"decoder produced {tuple(x.shape[-3:])}, not {self.observation_shape}"
            )
        return x.reshape(*lead, *self.observation_shape)


def make_sf_conv(
    observation_shape: Sequence[int] = (12, 84, 84),
    num_actions: int = 4,
    *,
    preset: str = "second_order",
    feature_dim: int | None = None,
    beta: float | None = None,
    z_factor: int = 1,
    num_hidden: int = 2,
    rank: int | None = None,
    strides: Sequence[int] | None = None,
    decoder_strides: Sequence[int] | None = None,
    decoder_padding: Sequence[int] | None = None,
    encoder_activation: str | None = "relu",
    phi_norm: str = "none",
    encoder_hidden: int = 0,
    encoder_hidden_activation: str = "tanh",
    head_activation: str = "relu",
    reconstruction: bool = True,
    in_keys: Sequence[NestedKey] = ("pixels",),
    action_space: str = "one-hot",
    channels_last: bool = False,
    reconstruct: str = "stack",
    head_input: str = "phi",
    subpixel_decoder: bool = False,
) -> SFValueOperator:
    """The paper's pixel SF model for Doom (Appendix D.3).

    ``preset="linear"``: ``z = 512``, ``beta = 0``, a 3-layer conv encoder
    ``(32, 8x8), (64, 4x4), (64, 3x3)`` and a 5-layer transposed-conv decoder
    ``(256, 4), (128, 4), (64, 4), (32, 4), (C, 3)``. ``preset="second_order"``:
    ``z = 256``, ``beta = 1``, encoder ``(16, 8x8), (32, 4x4)``, decoder
    ``(16, 4), (C, 8)``. The psi and Lambda pathways are :func:`~torchrl_sosf.modules.models.mlp_head` with
    ``num_hidden`` hidden layers of width ``z_factor * z``; Lambda outputs the packed
    upper triangle, ``num_actions * z(z+1)/2`` values (``4 x 32,896`` for ``z = 256``)
    and is not built when ``beta == 0``.

    Args:
        observation_shape: ``(C, H, W)``; ``(12, 84, 84)`` for 4 stacked RGB frames.
        num_actions: number of discrete actions.

    Keyword Args:
        preset: ``"second_order"`` or ``"linear"`` (the conv stacks and defaults).
        feature_dim: ``z`` (``None``: the preset's 256 / 512).
        beta: ``None``: the preset's (1 / 0).
        z_factor, num_hidden, rank, phi_norm: as in
            :func:`~torchrl_sosf.modules.make_sf_mlp`.
        strides, decoder_strides, decoder_padding: override the preset's (DQN-like
            strides; ``1`` everywhere is the stride-free reading of the appendix).
        encoder_hidden, encoder_hidden_activation: a hidden layer of this width between
            the convolutions and ``phi`` (:class:`PixelEncoder`'s ``hidden_features``,
            ``hidden_activation``); ``0`` (default, the paper's): none.
        reconstruction: build the decoder.
        in_keys: the pixel key (default ``("pixels",)``).
        channels_last: the encoder and decoder convolutions in the channels-last
            memory format (equal to float rounding; see :class:`PixelEncoder`).
            Default ``False``.
        reconstruct: what the decoder outputs: ``"stack"`` (all ``C`` channels, the
            model's input; default) or ``"newest"`` (the newest RGB frame, the last 3
            channels, as the paper's decoder with 3 outputs; its target is
            ``PixelReplayTransform(newest_key=...)``'s entry, set as the loss's
            ``reconstruction_target``).
        head_input: what the psi and Lambda heads read: ``"phi"`` (default, the
            paper's) or ``"hidden"``, the encoder's layer before ``phi`` (the
            ``encoder_hidden`` layer, the flattened convolutions without one); see
            :class:`~torchrl_sosf.modules.SFValueOperator`.
        subpixel_decoder: the decoder's transposed convolutions as stride-1
            convolutions and pixel shuffles where their kernel is a multiple of their
            stride (:class:`PixelDecoder`'s ``subpixel``; equal to float rounding).
            Default ``False``.

    Examples:
        >>> op = make_sf_conv(feature_dim=16, z_factor=1)
        >>> op.encoder.conv_output_shape, op.decoder.seed_shape
        ((32, 9, 9), (32, 9, 9))
        >>> op.lambda_head[-1].out_features == 4 * 16 * 17 // 2
        True
    """
    p = CONV_PRESETS[check_choice("preset", preset, CONV_PRESETS)]
    observation_shape = check_ints("observation_shape", observation_shape, 3, minimum=1, what=_CHW)
    num_actions = check_int("num_actions", num_actions, 1)
    z = check_int("feature_dim (z)", p["feature_dim"] if feature_dim is None else feature_dim, 1)
    beta = p["beta"] if beta is None else beta
    z_factor = check_int("z_factor", z_factor, 1)
    num_hidden = check_int("num_hidden", num_hidden, 0)
    hidden = z_factor * z

    encoder = PixelEncoder(
        observation_shape,
        z,
        layers=p["encoder"],
        strides=p["encoder_strides"] if strides is None else strides,
        activation=encoder_activation,
        channels_last=channels_last,
        phi_norm=phi_norm,
        hidden_features=encoder_hidden,
        hidden_activation=encoder_hidden_activation,
    )
    check_choice("reconstruct", reconstruct, RECONSTRUCT)
    decoder = None
    if reconstruction:
        decoder = PixelDecoder(
            observation_shape,
            z,
            in_channels=p["encoder"][-1][0],
            layers=p["decoder"],
            strides=p["decoder_strides"] if decoder_strides is None else decoder_strides,
            padding=p["decoder_padding"] if decoder_padding is None else decoder_padding,
            channels_last=channels_last,
            out_channels=FRAME_CHANNELS if reconstruct == "newest" else None,
            subpixel=subpixel_decoder,
        )
    return sf_operator_from_encoder(
        encoder,
        decoder,
        feature_dim=z,
        num_actions=num_actions,
        beta=beta,
        hidden_features=hidden,
        num_hidden=num_hidden,
        rank=rank,
        head_activation=head_activation,
        in_keys=in_keys,
        action_space=action_space,
        head_input=head_input,
    )


def parameter_breakdown(op: SFValueOperator) -> dict[str, int]:
    """Parameters per part (``encoder``, ``decoder``, ``psi_head``, ``lambda_head``,
    ``reward``, ``total``); ``L``/``R`` are not counted when ``beta == 0``.

    Examples:
        >>> parameter_breakdown(make_sf_conv(feature_dim=8))["lambda_head"]  # 8*8+8 + 8*8+8 + 8*144+144
        1440
    """
    count = lambda m: 0 if m is None else sum(p.numel() for p in m.parameters())  # noqa: E731
    parts = {
        "encoder": count(op.encoder),
        "decoder": count(op.decoder),
        "psi_head": count(op.psi_head),
        "lambda_head": count(op.lambda_head),
        "reward": op.reward.o.numel()
        + (0 if op.beta == 0 else op.reward.L.numel() + op.reward.R.numel()),
    }
    parts["total"] = sum(parts.values())
    return parts


class PixelReplayTransform(Transform):
    """Replay-buffer transform for pixel observations.

    * on ``extend`` (``inv``): drops the policy outputs that the loss recomputes
      (``keys.recomputable()`` of :class:`~torchrl_sosf.modules.SFKeys`: ``phi``,
      ``psi``, ``lambda``, ``action_value``, ``chosen_action_value``): the packed
      ``lambda`` alone is ``4 x 32,896`` floats per frame for ``z = 256``;
    * on ``sample`` (``forward``): converts ``uint8`` pixels (root and ``"next"``)
      to ``float32`` in ``[0, 1]``, so the reconstruction target matches the
      decoder's output scale while the storage keeps ``uint8`` (4x smaller).

    Built on TorchRL's documented ``Transform`` hooks: the pixel keys are its
    ``in_keys`` and ``_apply_transform`` converts one of them (so ``forward`` and
    ``_call`` are the base class's, and a missing key is skipped), and
    ``_inv_call`` drops the keys (the hook that both ``inv`` and a ``Compose``, the
    replay buffer's wrapper, call).

    Args:
        pixel_keys (sequence of NestedKey): the pixel entries; their ``"next"``
            counterparts are converted too. Defaults to ``("pixels",)``.
        drop_keys (sequence of NestedKey, optional): what ``inv`` drops. Defaults to
            ``keys.recomputable()``.
        keys (SFKeys, optional): the policy's keys, e.g. ``model.keys``, from which
            the default ``drop_keys`` come. Defaults to ``SFKeys()``.
        newest_key (NestedKey, optional): on ``sample``, also write the newest frame of
            the first pixel entry (its last 3 channels, float) under this key: the
            reconstruction target of ``make_sf_conv(reconstruct="newest")``. Defaults
            to ``None`` (nothing written).

    Examples:
        >>> from tensordict import TensorDict
        >>> t = PixelReplayTransform()
        >>> td = TensorDict({"pixels": torch.full((2, 3, 4, 4), 255, dtype=torch.uint8),
        ...                  "lambda": torch.zeros(2, 5)}, [2])
        >>> stored = t.inv(td)
        >>> "lambda" in stored.keys(), t(stored)["pixels"].max().item()
        (False, 1.0)
    """

    DROP_KEYS = SFKeys().recomputable()

    def __init__(
        self,
        pixel_keys: Sequence[NestedKey] = ("pixels",),
        drop_keys: Sequence[NestedKey] | None = None,
        *,
        keys: SFKeys | None = None,
        newest_key: NestedKey | None = None,
    ):
        keys_ = [pixel_keys] if isinstance(pixel_keys, str) else list(pixel_keys)
        pixels = keys_ + [("next", k) if isinstance(k, str) else ("next", *k) for k in keys_]
        super().__init__(in_keys=pixels, out_keys=pixels)
        self.set_missing_tolerance(True)
        self.pixel_keys = pixels
        default = (SFKeys() if keys is None else keys).recomputable()
        self.drop_keys = list(default if drop_keys is None else drop_keys)
        self.newest_key = newest_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = super().forward(tensordict)
        if self.newest_key is not None:
            pixels = tensordict.get(self.pixel_keys[0])
            tensordict.set(self.newest_key, pixels[..., -FRAME_CHANNELS:, :, :])
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict.exclude(*self.drop_keys)

    def _apply_transform(self, value: torch.Tensor) -> torch.Tensor:
        return to_float_pixels(value) if value.dtype == torch.uint8 else value
