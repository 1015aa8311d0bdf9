"""Losses: :class:`SecondOrderSFLoss` (training) and :class:`SFRewardLoss` (transfer)."""

from torchrl_sosf.objectives.reward_loss import SFRewardLoss
from torchrl_sosf.objectives.sf_loss import SecondOrderSFLoss

__all__ = ["SecondOrderSFLoss", "SFRewardLoss"]
