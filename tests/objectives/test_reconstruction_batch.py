"""``SecondOrderSFLoss(reconstruction_batch=k)``: the decoder on a subsample of the batch.

On the ``preset=cpu`` Doom model (second-order, z = 32, z_factor 2, the newest frame
reconstructed) and loss (``q_td_weight=1``, Double DQN targets, gamma 0.95), on a fixed
batch of pixels.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_sosf.modules import make_sf_conv
from torchrl_sosf.objectives import SecondOrderSFLoss

NEWEST = "pixels_newest"


def pixel_batch(n: int = 12, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    pixels = torch.rand(n, 12, 84, 84, generator=g)
    next_pixels = torch.rand(n, 12, 84, 84, generator=g)
    return TensorDict(
        {
            "pixels": pixels,
            NEWEST: pixels[..., -3:, :, :],
            "action": torch.nn.functional.one_hot(torch.randint(4, (n,), generator=g), 4),
            ("next", "pixels"): next_pixels,
            ("next", "reward"): torch.randn(n, 1, generator=g),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.arange(n).reshape(n, 1) % 5 == 0,
        },
        [n],
    )


def cpu_preset_loss(**kwargs) -> SecondOrderSFLoss:
    torch.manual_seed(0)
    op = make_sf_conv(
        (12, 84, 84), 4, preset="second_order", feature_dim=32, z_factor=2, reconstruct="newest"
    )
    loss = SecondOrderSFLoss(op, gamma=0.95, q_td_weight=1.0, double_q=True, **kwargs)
    loss.set_keys(reconstruction_target=NEWEST)
    return loss


def outputs_and_grads(loss: SecondOrderSFLoss, data: TensorDict):
    out = loss(data.clone())
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    loss.zero_grad(set_to_none=True)
    total.backward()
    grads = {n: p.grad for n, p in loss.named_parameters() if p.grad is not None}
    return out, grads


def test_the_whole_batch_is_the_default_bit_for_bit():
    data = pixel_batch()
    out, grads = outputs_and_grads(cpu_preset_loss(), data)
    out_k, grads_k = outputs_and_grads(cpu_preset_loss(reconstruction_batch=len(data)), data)
    assert set(out.keys()) == set(out_k.keys())
    for key in out.keys():
        assert torch.equal(out[key], out_k[key]), key
    assert grads.keys() == grads_k.keys() and len(grads) > 10
    for name in grads:
        assert torch.equal(grads[name], grads_k[name]), name


def test_a_subsample_decodes_the_first_k_and_changes_only_the_reconstruction():
    data = pixel_batch()
    full = cpu_preset_loss()
    sub = cpu_preset_loss(reconstruction_batch=4)
    seen = []
    sub.decoder.register_forward_hook(lambda _m, inp, _out: seen.append(inp[0].shape[0]))
    out, _ = outputs_and_grads(full, data)
    out_k, grads_k = outputs_and_grads(sub, data)
    assert seen == [4]  # the decoder ran on 4 of the 12 transitions
    for key in out.keys():
        if key != "loss_reconstruction":
            assert torch.equal(out[key], out_k[key]), key
    # the mean reconstruction error of the first 4 transitions, from the whole-batch loss
    per_sample = cpu_preset_loss(reduction="none")
    recon = per_sample.decoder(per_sample.value_operator.features(data["pixels"]))
    expected = (recon - data[NEWEST]).pow(2).flatten(1).mean(-1)[:4].mean()
    torch.testing.assert_close(out_k["loss_reconstruction"], expected)
    assert not torch.equal(out_k["loss_reconstruction"], out["loss_reconstruction"])
    assert all(p.grad is not None for p in sub.decoder.parameters())


def test_reconstruction_batch_names_what_is_wrong():
    with pytest.raises(ValueError, match="reconstruction_batch=4 needs reduction 'mean' or 'sum'"):
        cpu_preset_loss(reconstruction_batch=4, reduction="none")
    with pytest.raises(ValueError, match="reconstruction_batch must be None .* or an int >= 1"):
        cpu_preset_loss(reconstruction_batch=0)
    with pytest.raises(TypeError, match="reconstruction_batch must be None or an int"):
        cpu_preset_loss(reconstruction_batch=True)


def test_the_config_field_reaches_the_loss():
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import TrainConfig

    cfg = TrainConfig()
    env = builders.make_env(cfg.env, num_envs=2, seed=0)
    model = builders.make_model(cfg, env)
    assert builders.make_loss(cfg, model).reconstruction_batch is None  # 0: the whole batch
    cfg.loss.reconstruction_batch = 8
    assert builders.make_loss(cfg, model).reconstruction_batch == 8
