"""SubPixelConvTranspose2d against nn.ConvTranspose2d: outputs, gradients, checkpoints."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_sosf.modules import SubPixelConvTranspose2d, make_sf_conv


@pytest.mark.parametrize(
    "c_in, c_out, kernel, stride, size",
    [
        (16, 3, 8, 4, 20),  # the Doom decoder's last layer: 20x20 -> 84x84
        (32, 16, 4, 2, 9),  # its first: 9x9 -> 20x20
        (5, 2, (6, 4), (3, 2), (7, 5)),  # unequal strides: the manual shuffle
        (4, 4, 2, 2, 3),  # one tap per phase
    ],
)
def test_equals_the_transposed_convolution_and_its_gradients(c_in, c_out, kernel, stride, size):
    torch.manual_seed(0)
    ref = nn.ConvTranspose2d(c_in, c_out, kernel, stride)
    layer = SubPixelConvTranspose2d(c_in, c_out, kernel, stride)
    layer.load_state_dict(ref.state_dict())  # the same keys and layout
    assert layer.subpixel
    h, w = (size, size) if isinstance(size, int) else size
    x = torch.randn(3, c_in, h, w, requires_grad=True)
    want, got = ref(x), layer(x)
    assert got.shape == want.shape
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    grad = torch.randn_like(want)
    want_grads = torch.autograd.grad(want, (x, ref.weight, ref.bias), grad)
    got_grads = torch.autograd.grad(got, (x, layer.weight, layer.bias), grad)
    for g, r in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "kwargs", [{"padding": 1}, {"output_padding": 1}, {"dilation": 2}, {"groups": 2}]
)
def test_other_layers_take_the_transposed_convolution_itself(kwargs):
    torch.manual_seed(0)
    ref = nn.ConvTranspose2d(4, 4, 4, 2, **kwargs)
    layer = SubPixelConvTranspose2d(4, 4, 4, 2, **kwargs)
    layer.load_state_dict(ref.state_dict())
    assert not layer.subpixel
    x = torch.randn(2, 4, 5, 5)
    assert torch.equal(layer(x), ref(x))  # the same kernel: bit for bit


def test_kernel_not_a_multiple_of_the_stride_falls_back():
    assert not SubPixelConvTranspose2d(4, 4, 3, 2).subpixel


def test_the_doom_decoder_with_subpixel_equals_the_native_one():
    """make_sf_conv(subpixel_decoder=True): the same parameters, the same reconstruction
    to rounding, and the checkpoint of one loads into the other."""
    native = make_sf_conv(feature_dim=8, z_factor=1, reconstruct="newest")
    fast = make_sf_conv(feature_dim=8, z_factor=1, reconstruct="newest", subpixel_decoder=True)
    assert all(
        isinstance(m, SubPixelConvTranspose2d) and m.subpixel
        for m in fast.decoder.modules()
        if isinstance(m, nn.ConvTranspose2d)
    )
    fast.load_state_dict(native.state_dict())
    phi = torch.rand(4, 8)
    torch.testing.assert_close(fast.decoder(phi), native.decoder(phi), rtol=1e-5, atol=1e-5)
