"""Replay-buffer parts: :class:`RareEventSampler` (a fixed share of each batch from rare
transitions, e.g. a sparse goal)."""

from torchrl_sosf.data.samplers import RareEventSampler

__all__ = ["RareEventSampler"]
