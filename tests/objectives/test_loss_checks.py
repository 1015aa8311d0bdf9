"""A batch the losses cannot read is refused with the missing key and the expected layout."""

from __future__ import annotations

import pytest
import torch
from test_loss import N_ACT, N_OBS, batch, model
from torch import nn

from torchrl_sosf.modules import make_sf_mlp
from torchrl_sosf.objectives import SecondOrderSFLoss, SFRewardLoss


@pytest.mark.parametrize(
    "key, layout",
    [
        ("observation", "[16, ...]"),
        (("next", "observation"), "[16, ...]"),
        (("next", "reward"), "[16, 1]"),
        ("action", f"one-hot [16, {N_ACT}]"),
        (("next", "terminated"), "[16, 1]"),
    ],
)
def test_missing_key_is_named_with_its_layout(key, layout):
    data = batch().exclude(key)
    with pytest.raises(KeyError) as err:
        SecondOrderSFLoss(model(), gamma=0.9)(data)
    message = str(err.value)
    shown = repr(key)
    assert message.startswith(f"SecondOrderSFLoss: the batch has no {shown} (expected {layout}")
    assert "it holds 'action'" in message or key == "action"


def test_integer_action_where_one_hot_is_expected():
    data = batch()
    data["action"] = data["action"].argmax(-1)  # [16] indices
    with pytest.raises(ValueError) as err:
        SecondOrderSFLoss(model(), gamma=0.9)(data)
    message = str(err.value)
    assert "'action' must be one-hot of shape [16, 3], got shape [16] (torch.int64)" in message
    assert "action_space='categorical'" in message


def test_reward_loss_names_a_missing_reward():
    data = batch().exclude(("next", "reward"))
    with pytest.raises(KeyError, match=r"SFRewardLoss: the batch has no \('next', 'reward'\)"):
        SFRewardLoss(model(), init_value=0.1)(data)


def test_categorical_layouts_still_pass():
    op = make_sf_mlp(N_OBS, N_ACT, feature_dim=4, beta=1.0, action_space="categorical")
    data = batch()
    data["action"] = data["action"].argmax(-1)
    out = SecondOrderSFLoss(op, gamma=0.9)(data)
    assert torch.isfinite(out["loss_psi"])
    data["action"] = nn.functional.one_hot(data["action"], N_ACT).float()  # floats are fine
    out = SecondOrderSFLoss(model(), gamma=0.9)(data)
    assert torch.isfinite(out["loss_psi"])
