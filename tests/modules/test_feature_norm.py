"""FeatureNorm and the phi_norm option of the MLP and conv models."""

from __future__ import annotations

import pytest
import torch

from torchrl_sosf.modules import FEATURE_NORMS, FeatureNorm, make_sf_conv, make_sf_mlp


def test_l2_gives_unit_norm_and_keeps_zero_features_zero():
    phi = torch.rand(16, 6, generator=torch.Generator().manual_seed(0)) + 0.1  # no zero row
    phi[0] = 0.0
    out = FeatureNorm("l2", 6)(phi)
    torch.testing.assert_close(out[1:].norm(dim=-1), torch.ones(15))
    assert torch.equal(out[0], torch.zeros(6))
    assert torch.allclose(out[1:] * phi[1:].norm(dim=-1, keepdim=True), phi[1:])  # direction kept


def test_layer_norm_standardises_each_feature_vector():
    out = FeatureNorm("layer_norm", 8)(torch.randn(32, 8) * 5 + 3)
    torch.testing.assert_close(out.mean(-1), torch.zeros(32), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.std(-1, unbiased=False), torch.ones(32), atol=1e-3, rtol=0)
    assert sum(p.numel() for p in FeatureNorm("layer_norm", 8).parameters()) == 16


def test_none_is_the_identity_and_bad_names_are_refused():
    phi = torch.randn(4, 3)
    assert torch.equal(FeatureNorm("none", 3)(phi), phi)
    assert FEATURE_NORMS == ("none", "l2", "layer_norm")
    with pytest.raises(ValueError, match=r"phi_norm must be one of \('none', 'l2', 'layer_norm'\)"):
        make_sf_mlp(4, 2, feature_dim=3, phi_norm="batch")


def test_models_normalise_phi_and_bound_the_successor_scale():
    torch.manual_seed(0)  # no activation: no all-zero phi (which l2 leaves at zero)
    mlp = make_sf_mlp(5, 3, feature_dim=4, phi_norm="l2", encoder_activation="none")
    phi = mlp.features(torch.randn(10, 5) * 100)
    torch.testing.assert_close(phi.norm(dim=-1), torch.ones(10))
    conv = make_sf_conv((12, 84, 84), 4, feature_dim=8, phi_norm="l2")
    pixels = torch.randint(0, 256, (2, 12, 84, 84), dtype=torch.uint8)
    torch.testing.assert_close(conv.features(pixels).norm(dim=-1), torch.ones(2))
    # l2 adds no parameter to the encoder, layer_norm its scale and shift (2 z)
    count = lambda op: sum(p.numel() for p in op.encoder.parameters())  # noqa: E731
    plain = make_sf_conv((12, 84, 84), 4, feature_dim=8)
    layer = make_sf_conv((12, 84, 84), 4, feature_dim=8, phi_norm="layer_norm")
    assert count(conv) == count(plain) and count(layer) == count(plain) + 16
