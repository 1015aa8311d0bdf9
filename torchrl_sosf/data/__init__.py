"""Replay-buffer and collector parts: :class:`RareEventSampler` (a fixed share of each
batch from rare transitions, e.g. a sparse goal) and :class:`NStepReturns` (n-step
returns beside the one-step transition, for ``loss_q``)."""

from torchrl_sosf.data.n_step import NStepReturns
from torchrl_sosf.data.samplers import RareEventSampler

__all__ = ["NStepReturns", "RareEventSampler"]
