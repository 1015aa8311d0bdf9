"""Replay-buffer and collector parts: :class:`RareEventSampler` (a fixed share of each
batch from rare transitions, e.g. a sparse goal), :class:`NStepReturns` (n-step
returns beside the one-step transition, for ``loss_q``) and
:class:`FrameOnceReplayBuffer` (pixel stacks stored one frame each, rebuilt when sampled)."""

from torchrl_sosf.data.frame_once import FrameOnceReplayBuffer
from torchrl_sosf.data.n_step import NStepReturns
from torchrl_sosf.data.samplers import RareEventSampler

__all__ = ["FrameOnceReplayBuffer", "NStepReturns", "RareEventSampler"]
