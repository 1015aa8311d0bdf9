"""Losses: :class:`SecondOrderSFLoss`."""

from torchrl_sosf.objectives.sf_loss import SecondOrderSFLoss

__all__ = ["SecondOrderSFLoss"]
