"""The pixel (Doom) SF models of Appendix D.3: shapes, parameter counts, gradient routing."""

from __future__ import annotations

import doctest

import pytest
import torch
from tensordict import TensorDict

import torchrl_sosf.modules.conv as conv
from torchrl_sosf.modules import (
    PixelReplayTransform,
    SFValueOperator,
    count_parameters,
    make_sf_conv,
    packed_outer,
    packed_size,
    parameter_breakdown,
    sf_operator_from_encoder,
)
from torchrl_sosf.objectives import SecondOrderSFLoss

torch.set_num_threads(1)
OBS = (12, 84, 84)


def _conv(c_in, c_out, k):
    return c_out * (c_in * k * k + 1)


def _linear(n_in, n_out):
    return n_out * (n_in + 1)


def _head(z, out, hidden, num_hidden=2):
    return _linear(z, hidden) + (num_hidden - 1) * _linear(hidden, hidden) + _linear(hidden, out)


def _deconv(c_in, c_out, k):
    return c_in * c_out * k * k + c_out  # ConvTranspose2d weight (in, out, k, k)


def expected_counts(preset, z, z_factor, actions=4, strided=True):
    """Parameter counts by formula (the spatial sizes are worked out by hand)."""
    h = z_factor * z
    if preset == "linear":
        # 84 -(8, s4)-> 20 -(4, s2)-> 9 -(3, s1)-> 7; stride 1: 77, 74, 72
        side = 7 if strided else 72
        encoder = _conv(12, 32, 8) + _conv(32, 64, 4) + _conv(64, 64, 3) + _linear(64 * side**2, z)
        # seed 7x7 (strided, solved backwards from 84) or 70x70 (84 - 3 - 3 - 3 - 3 - 2)
        seed = 7 if strided else 70
        decoder = _linear(z, 64 * seed**2) + sum(
            _deconv(c_in, c_out, k)
            for c_in, c_out, k in (
                (64, 256, 4),
                (256, 128, 4),
                (128, 64, 4),
                (64, 32, 4),
                (32, 12, 3),
            )
        )
        lam, reward = 0, z  # beta = 0: no Lambda head, only o counts
    else:
        # 84 -(8, s4)-> 20 -(4, s2)-> 9; stride 1: 77, 74 (the seed mirrors it)
        side = 9 if strided else 74
        encoder = _conv(12, 16, 8) + _conv(16, 32, 4) + _linear(32 * side**2, z)
        decoder = _linear(z, 32 * side**2) + _deconv(32, 16, 4) + _deconv(16, 12, 8)
        lam = _head(z, actions * packed_size(z), h)
        reward = z + 2 * z * z  # o, and L, R of rank z
    psi = _head(z, actions * z, h)
    return {
        "encoder": encoder,
        "decoder": decoder,
        "psi_head": psi,
        "lambda_head": lam,
        "reward": reward,
        "total": encoder + decoder + psi + lam + reward,
    }


@pytest.mark.parametrize("preset, z", [("linear", 512), ("second_order", 256)])
def test_paper_presets_shapes(preset, z):
    op = make_sf_conv(OBS, 4, preset=preset)
    assert op.feature_dim == z and op.beta == (0.0 if preset == "linear" else 1.0)
    pixels = torch.rand(3, *OBS)
    td = op(TensorDict({"pixels": pixels}, [3]))
    assert td["phi"].shape == (3, z)
    assert td["psi"].shape == (3, 4, z)
    assert td["action_value"].shape == (3, 4) and td["action"].shape == (3, 4)
    if preset == "second_order":
        assert td["lambda"].shape == (3, 4, 32_896)  # z(z+1)/2 for z = 256
        assert op.lambda_head[-1].out_features == 4 * 32_896
    else:
        assert op.lambda_head is None and "lambda" not in td.keys()
    # decoder reproduces the observation shape, all 12 channels
    assert op.decoder(td["phi"]).shape == (3, *OBS)


@pytest.mark.parametrize("preset", ["linear", "second_order"])
@pytest.mark.parametrize("shape", [OBS, (3, 64, 64), (12, 60, 80), (4, 96, 72)])
@pytest.mark.parametrize("strided", [True, False])
def test_decoder_reproduces_input_shape(preset, shape, strided):
    kw = {} if strided else {"strides": 1, "decoder_strides": 1, "decoder_padding": 0}
    op = make_sf_conv(shape, 3, preset=preset, feature_dim=8, **kw)
    lead = (2, 3) if strided else (1, 1)  # two leading batch dims (stride 1 is slow on CPU)
    phi = op.encoder(torch.rand(*lead, *shape))
    assert phi.shape == (*lead, 8)
    assert op.decoder(phi).shape == (*lead, *shape)


def test_uint8_and_unbatched_pixels():
    op = make_sf_conv(OBS, 4, feature_dim=8)
    x = torch.randint(0, 256, OBS, dtype=torch.uint8)
    torch.testing.assert_close(op.encoder(x), op.encoder(x.float() / 255))
    assert op.encoder(x).shape == (8,)


def test_shape_mismatches_raise_clear_errors():
    op = make_sf_conv(OBS, 4, feature_dim=8)
    with pytest.raises(
        ValueError, match=r"expects pixels of shape \[\.\.\., 12, 84, 84\], got \(2, 3, 84, 84\)"
    ):
        op(TensorDict({"pixels": torch.rand(2, 3, 84, 84)}, [2]))
    with pytest.raises(
        ValueError, match=r"encoder layer 2 \(kernel 3, stride 1\) does not fit its 2x2 input"
    ):
        make_sf_conv((12, 30, 30), 4, preset="linear")
    with pytest.raises(ValueError, match="observation_shape must be"):
        make_sf_conv((84, 84), 4)
    with pytest.raises(ValueError, match="preset must be one of"):
        make_sf_conv(OBS, 4, preset="big")
    with pytest.raises(ValueError, match="strides must be an int or 2 ints"):
        make_sf_conv(OBS, 4, strides=(4, 2, 1))
    with pytest.raises(TypeError, match="pixels must be uint8 or floating point"):
        conv.to_float_pixels(torch.zeros(2, dtype=torch.int64))


@pytest.mark.parametrize(
    "preset, z, z_factor, strided",
    [
        ("linear", 512, 1, True),
        ("second_order", 256, 1, True),
        ("second_order", 16, 2, True),
        ("linear", 512, 4, False),
        ("second_order", 256, 8, True),
        ("second_order", 256, 4, False),
    ],
)
def test_parameter_counts_match_formula(preset, z, z_factor, strided):
    kw = {} if strided else {"strides": 1, "decoder_strides": 1, "decoder_padding": 0}
    with torch.device("meta"):  # the stride-1 models have ~230-340M parameters
        op = make_sf_conv(OBS, 4, preset=preset, feature_dim=z, z_factor=z_factor, **kw)
    parts = parameter_breakdown(op)
    assert parts == expected_counts(preset, z, z_factor, strided=strided)
    assert parts["total"] == count_parameters(op)


def test_lambda_head_dominates_the_second_order_model():
    with torch.device("meta"):
        op = make_sf_conv(OBS, 4, preset="second_order", z_factor=8)
    parts = parameter_breakdown(op)
    assert parts["lambda_head"] > 0.95 * parts["total"]
    assert parts["lambda_head"] > 2048 * 4 * 32_896  # hidden width x 4 x 32,896 (+ the rest)


def _pixel_batch(batch=6, dtype=torch.float32):
    def pix():
        x = torch.randint(0, 256, (batch, *OBS), dtype=torch.uint8)
        return x if dtype == torch.uint8 else x.float() / 255

    return TensorDict(
        {
            "pixels": pix(),
            "action": torch.nn.functional.one_hot(torch.randint(4, (batch,)), 4),
            "next": {
                "pixels": pix(),
                "reward": torch.full((batch, 1), -0.01),
                "done": torch.zeros(batch, 1, dtype=torch.bool),
                "terminated": torch.zeros(batch, 1, dtype=torch.bool),
            },
        },
        [batch],
    )


@pytest.mark.parametrize("preset", ["linear", "second_order"])
def test_gradient_routing_with_conv_encoder(preset):
    op = make_sf_conv(OBS, 4, preset=preset, feature_dim=16)
    loss = SecondOrderSFLoss(op, gamma=0.99)
    out = loss(_pixel_batch())
    enc = list(loss.encoder_network_params.values(True, True))
    dec = list(op.decoder.parameters())
    heads = [
        p
        for k in ("psi_network_params", "lambda_network_params")
        if hasattr(loss, k)
        for p in getattr(loss, k).values(True, True)
    ]
    names = ["loss_psi", "loss_reward", "loss_reconstruction"] + (
        ["loss_lambda"] if preset != "linear" else []
    )
    grads = {
        name: torch.autograd.grad(
            out[name], enc + dec + heads, allow_unused=True, retain_graph=True
        )
        for name in names
    }
    touched = lambda gs: [g is not None and g.abs().sum() > 0 for g in gs]  # noqa: E731
    n_enc, n_dec = len(enc), len(dec)
    for name in ("loss_psi", "loss_lambda"):
        if name in grads:
            t = touched(grads[name])
            assert not any(t[: n_enc + n_dec]), f"{name} reached the encoder / decoder"
            assert any(t[n_enc + n_dec :])
    assert all(touched(grads["loss_reconstruction"])[: n_enc + n_dec])
    assert any(touched(grads["loss_reward"])[:n_enc])


def test_loss_forward_backward_on_uint8_pixel_batch():
    """uint8 pixels as stored by the replay buffer, converted on sampling."""
    op = make_sf_conv(OBS, 4, preset="second_order", feature_dim=16, z_factor=2)
    loss = SecondOrderSFLoss(op, gamma=0.99)
    t = PixelReplayTransform()
    stored = t.inv(op(_pixel_batch(dtype=torch.uint8)))
    assert "lambda" not in stored.keys() and stored["pixels"].dtype == torch.uint8
    batch = t(stored)
    assert batch["pixels"].dtype == batch["next", "pixels"].dtype == torch.float32
    assert 0 <= batch["pixels"].min() and batch["pixels"].max() <= 1
    out = loss(batch)
    total = sum(out[k] for k in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"))
    assert torch.isfinite(total)
    total.backward()
    assert op.encoder.conv[0].weight.grad is not None
    assert op.decoder.deconv[-1].weight.grad is not None
    assert op.lambda_head[-1].weight.grad is not None


def test_docstring_examples():
    result = doctest.testmod(conv, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_pixel_replay_transform_in_a_replay_buffer():
    """Through TorchRL's own Compose / replay-buffer calls (the public hooks)."""
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_sosf.modules import SFKeys

    op = make_sf_conv((12, 36, 36), 3, preset="second_order", feature_dim=4)
    data = TensorDict(
        {
            "pixels": torch.randint(0, 256, (5, 12, 36, 36), dtype=torch.uint8),
            ("next", "pixels"): torch.randint(0, 256, (5, 12, 36, 36), dtype=torch.uint8),
        },
        [5],
    )
    data = op(data)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(10), batch_size=4, transform=PixelReplayTransform()
    )
    buffer.extend(data)
    stored = buffer.storage[:5]
    assert set(SFKeys().recomputable()).isdisjoint(stored.keys())
    assert "action" in stored.keys() and stored["pixels"].dtype == torch.uint8
    sample = buffer.sample()
    for key in ("pixels", ("next", "pixels")):
        assert sample[key].dtype == torch.float32 and sample[key].max() <= 1.0
    torch.testing.assert_close(buffer.storage[:1]["pixels"].float() / 255, buffer[:1]["pixels"])
    # the drop list follows the policy's keys
    op.set_keys(psi="my_psi")
    t = PixelReplayTransform(keys=op.keys)
    assert "my_psi" in t.drop_keys and "psi" not in t.drop_keys
    # a missing pixel key is skipped, as before
    assert t(TensorDict({"x": torch.zeros(2)}, [2]))["x"].shape == (2,)


@pytest.mark.parametrize("preset", ["second_order", "linear"])
def test_channels_last_equals_default_to_rounding(preset):
    """channels_last=True: the same parameters give the same losses and gradients as the
    default layout, to float rounding (oneDNN sums in another order), and its conv
    weights and activations are channels-last."""
    torch.manual_seed(0)
    ops = [
        make_sf_conv(OBS, 4, preset=preset, feature_dim=8, z_factor=1, channels_last=cl)
        for cl in (False, True)
    ]
    ops[1].load_state_dict(ops[0].state_dict())
    assert ops[1].encoder.conv[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert not ops[0].encoder.conv[0].weight.is_contiguous(memory_format=torch.channels_last)
    batch = PixelReplayTransform()(_pixel_batch(dtype=torch.uint8))
    outs, grads = [], []
    for op in ops:
        out = SecondOrderSFLoss(op, gamma=0.99)(batch.clone())
        losses = [k for k in out.keys() if k.startswith("loss_")]
        sum(out[k] for k in losses).backward()
        outs.append(torch.stack([out[k] for k in sorted(losses)]))
        grads.append({n: p.grad.clone() for n, p in op.named_parameters() if p.grad is not None})
    torch.testing.assert_close(outs[1], outs[0], rtol=1e-4, atol=1e-6)
    assert grads[0].keys() == grads[1].keys()
    for name in grads[0]:
        torch.testing.assert_close(grads[1][name], grads[0][name], rtol=1e-3, atol=1e-5)
    # a pixel batch in the default layout goes in unchanged; the output shape is the same
    x = batch["pixels"][:2]
    assert ops[1].encoder(x).shape == ops[0].encoder(x).shape == (2, 8)
    assert ops[1].decoder(ops[1].encoder(x)).shape == (2, *OBS)
    with pytest.raises(ValueError, match="channels_last must be True or False"):
        make_sf_conv(OBS, 4, channels_last="yes")


def test_reconstruct_newest_frame():
    """reconstruct="newest": a 3-channel decoder whose target is the newest frame (the last
    3 channels), written by PixelReplayTransform(newest_key=...); loss_reconstruction is
    the mean squared error against that frame (computed here by hand)."""
    torch.manual_seed(0)
    op = make_sf_conv(OBS, 4, preset="second_order", feature_dim=8, reconstruct="newest")
    assert op.decoder.observation_shape == (3, 84, 84)
    assert op.decoder.deconv[-1].out_channels == 3
    stack = make_sf_conv(OBS, 4, preset="second_order", feature_dim=8)
    assert parameter_breakdown(op)["decoder"] < parameter_breakdown(stack)["decoder"]
    t = PixelReplayTransform(newest_key="pixels_newest")
    batch = t(_pixel_batch(dtype=torch.uint8))
    assert torch.equal(batch["pixels_newest"], batch["pixels"][:, 9:12])
    loss = SecondOrderSFLoss(op, gamma=0.99)
    loss.set_keys(reconstruction_target="pixels_newest")
    out = loss(batch.clone())
    with torch.no_grad():
        expected = (op.decoder(op.encoder(batch["pixels"])) - batch["pixels"][:, 9:]).pow(2).mean()
    torch.testing.assert_close(out["loss_reconstruction"].detach(), expected)
    out["loss_reconstruction"].backward()
    assert op.decoder.deconv[-1].weight.grad is not None
    assert "pixels_newest" not in PixelReplayTransform()(_pixel_batch()).keys()
    with pytest.raises(ValueError, match="reconstruct"):
        make_sf_conv(OBS, 4, reconstruct="last")


def test_encoder_hidden_layer_is_a_wide_code_before_phi():
    """encoder_hidden=k: conv -> flatten -> Linear(., k) -> tanh -> Linear(k, z) -> ReLU; the
    default (0) keeps the paper's layers and state_dict keys."""
    paper = make_sf_conv(OBS, 4, feature_dim=8)
    op = make_sf_conv(OBS, 4, feature_dim=8, encoder_hidden=64)
    assert not any(k.startswith("encoder.hidden") for k in paper.state_dict())
    extra = set(op.state_dict()) - set(paper.state_dict())
    assert extra == {"encoder.hidden.0.weight", "encoder.hidden.0.bias"}
    flat = 32 * 9 * 9
    assert count_parameters(op) - count_parameters(paper) == _linear(flat, 64) + _linear(
        64, 8
    ) - _linear(flat, 8)
    x = torch.randint(0, 256, (3, *OBS), dtype=torch.uint8)
    enc = op.encoder
    by_hand = torch.relu(enc.fc(torch.tanh(enc.hidden[0](enc.conv(x.float() / 255).flatten(1)))))
    torch.testing.assert_close(enc(x), by_hand)
    relu = make_sf_conv(OBS, 4, feature_dim=8, encoder_hidden=64, encoder_hidden_activation="relu")
    assert isinstance(relu.encoder.hidden[1], torch.nn.ReLU)
    with pytest.raises(ValueError, match="hidden_features must be an int >= 0, got -1"):
        make_sf_conv(OBS, 4, feature_dim=8, encoder_hidden=-1)
    with pytest.raises(ValueError, match="hidden_activation must be one of"):
        make_sf_conv(OBS, 4, feature_dim=8, encoder_hidden=64, encoder_hidden_activation="cube")


def _hidden_reader(seed=0):
    torch.manual_seed(seed)
    return make_sf_conv(OBS, 4, feature_dim=6, encoder_hidden=24, head_input="hidden", num_hidden=0)


def test_heads_read_the_hidden_layer():
    """head_input="hidden": psi and Lambda are linear in the 24-unit tanh layer (a DQN's
    Q-layer input), phi stays the reward's feature."""
    op = _hidden_reader()
    assert op.psi_head[0].in_features == op.lambda_head[0].in_features == 24
    x = torch.randint(0, 256, (3, *OBS), dtype=torch.uint8)
    td = op(TensorDict({"pixels": x}, [3]))
    enc = op.encoder
    h = torch.tanh(enc.hidden[0](enc.conv(x.float() / 255).flatten(1)))
    torch.testing.assert_close(td["phi"], torch.relu(enc.fc(h)))
    torch.testing.assert_close(td["psi"], op.psi_head(h).view(3, 4, 6))
    torch.testing.assert_close(td["lambda"], op.lambda_head(h).view(3, 4, packed_size(6)))
    torch.testing.assert_close(td["action_value"], op.reward.value(td["psi"], td["lambda"]))
    # the default reads phi: the heads' input width is z
    assert make_sf_conv(OBS, 4, feature_dim=6, encoder_hidden=24).psi_head[0].in_features == 6
    # without a hidden layer, "hidden" is the flattened convolutions (32 x 9 x 9)
    flat = make_sf_conv(OBS, 4, feature_dim=6, head_input="hidden", num_hidden=0)
    assert flat.psi_head[0].in_features == flat.encoder.hidden_width == 32 * 9 * 9
    phi, hidden = flat.encoder.encode(x)
    assert hidden.shape == (3, 32 * 9 * 9) and torch.equal(phi, flat.encoder(x))


def test_hidden_reader_targets_and_gradients():
    """The lagged encoder's hidden layer feeds the lagged heads, phi^- the targets' phi term;
    a* (double_q) comes from the online hidden layer; loss_q reaches the hidden layer and
    the convolutions but not phi's projection (reward and reconstruction train that)."""
    op = _hidden_reader()
    loss = SecondOrderSFLoss(op, gamma=0.9, double_q=True, q_td_weight=1.0)
    data = _pixel_batch(batch=8)
    with torch.no_grad():  # the online networks move away from the lagged copies
        for p in [*op.psi_head.parameters(), *op.encoder.hidden.parameters()]:
            p.add_(0.3 * torch.randn_like(p))
    out = loss(data)
    with torch.no_grad():
        phi_l, h_l = loss._target("encoder_network").encode(data["next", "pixels"])
        psi_l = loss._target("psi_network")(h_l).view(8, 4, 6)
        lam_l = loss._target("lambda_network")(h_l).view(8, 4, packed_size(6))
        _, h_next = op.encoder.encode(data["next", "pixels"])
        best = op.reward.value(
            op.psi_head(h_next).view(8, 4, 6), op.lambda_head(h_next).view(8, 4, -1)
        )
        best = best.argmax(-1)
        idx, taken = torch.arange(8), data["action"].argmax(-1)
        psi_t = phi_l + 0.9 * psi_l[idx, best]
        lam_t = packed_outer(phi_l) + 0.9 * lam_l[idx, best]
        _, h = op.encoder.encode(data["pixels"])
        psi = op.psi_head(h).view(8, 4, 6)[idx, taken]
        lam = op.lambda_head(h).view(8, 4, -1)[idx, taken]
    assert not torch.allclose(h_l, h_next)  # the test tells lagged from online apart
    torch.testing.assert_close(out["loss_psi"], (psi - psi_t).pow(2).mean())
    torch.testing.assert_close(out["loss_lambda"], (lam - lam_t).pow(2).mean())

    def reaches(name, module):
        grads = torch.autograd.grad(
            out[name], list(module.parameters()), allow_unused=True, retain_graph=True
        )
        return any(g is not None and g.abs().sum() > 0 for g in grads)

    enc = op.encoder
    assert reaches("loss_q", enc.hidden) and reaches("loss_q", enc.conv)
    assert not reaches("loss_q", enc.fc)
    assert not reaches("loss_psi", enc) and not reaches("loss_lambda", enc)
    assert reaches("loss_reward", enc.fc) and reaches("loss_reconstruction", enc.fc)


def test_n_step_sf_targets_from_pixel_windows():
    """sf_n_step on a pixel model: psi's target sums phi^- of the window's stacks
    s_{t+1..t+k} (weights gamma^j, j < k) and bootstraps gamma^k psi^-(s_{t+k}, a*) through
    the lagged hidden layer; Lambda's likewise with phi phi^T (a window cut short at k = 2)."""
    op = _hidden_reader(seed=1)
    gamma, n = 0.9, 3
    loss = SecondOrderSFLoss(op, gamma=gamma, q_td_weight=1.0, q_n_step=True, sf_n_step=True)
    data = _pixel_batch(batch=4)
    path = torch.rand(4, n, *OBS)
    steps = torch.tensor([3, 3, 2, 1]).view(4, 1)
    data["n_step"] = TensorDict(
        {
            "pixels": path[torch.arange(4), steps.view(-1) - 1],
            "reward": torch.full((4, 1), -0.02),
            "terminated": torch.zeros(4, 1, dtype=torch.bool),
            "steps": steps,
            "path": {"pixels": path},
        },
        [4],
    )
    out = loss(data)
    with torch.no_grad():
        enc_l = loss._target("encoder_network")
        phi_path = enc_l(path.flatten(0, 1)).view(4, n, 6)
        _, h_k = enc_l.encode(data["n_step", "pixels"])
        psi_k = loss._target("psi_network")(h_k).view(4, 4, 6)
        lam_k = loss._target("lambda_network")(h_k).view(4, 4, packed_size(6))
        q_k = op.reward.value(psi_k, lam_k)
        best = q_k.argmax(-1)
        idx, taken = torch.arange(4), data["action"].argmax(-1)
        w = torch.where(torch.arange(n)[None] < steps, gamma ** torch.arange(n)[None], 0.0)
        psi_t = (w[..., None] * phi_path).sum(1) + gamma**steps * psi_k[idx, best]
        lam_t = (w[..., None] * packed_outer(phi_path)).sum(1) + gamma**steps * lam_k[idx, best]
        _, h = op.encoder.encode(data["pixels"])
        psi = op.psi_head(h).view(4, 4, 6)[idx, taken]
        lam = op.lambda_head(h).view(4, 4, -1)[idx, taken]
    torch.testing.assert_close(out["loss_psi"], (psi - psi_t).pow(2).mean())
    torch.testing.assert_close(out["loss_lambda"], (lam - lam_t).pow(2).mean())


def test_head_input_errors_name_the_field():
    with pytest.raises(
        ValueError, match=r"head_input must be one of \('phi', 'hidden'\), got 'wide'"
    ):
        make_sf_conv(OBS, 4, feature_dim=6, head_input="wide")
    with pytest.raises(
        ValueError, match="head_input='hidden' needs an encoder with a hidden_width"
    ):
        sf_operator_from_encoder(
            torch.nn.Linear(5, 3),
            None,
            feature_dim=3,
            num_actions=2,
            beta=1.0,
            hidden_features=6,
            head_input="hidden",
        )
    op = make_sf_conv(OBS, 4, feature_dim=6)
    with pytest.raises(ValueError, match=r"needs an encoder with an encode\(\*observations\)"):
        SFValueOperator(
            torch.nn.Linear(5, 6), op.psi_head, op.lambda_head, op.reward, 4, head_input="hidden"
        )
