"""``FeatureNorm``: a normalisation of the features ``phi`` that bounds ``psi`` and ``Lambda``."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from torchrl_sosf._validation import check_choice, check_int

__all__ = ["FeatureNorm", "FEATURE_NORMS"]

# "none": phi as the encoder's activation leaves it (the paper's)
FEATURE_NORMS: tuple[str, ...] = ("none", "l2", "layer_norm")


class FeatureNorm(nn.Module):
    """Normalises the last dim of ``phi``: ``"l2"`` (unit norm), ``"layer_norm"`` or ``"none"``.

    Why: ``psi`` sums discounted features, so its scale is ``|phi| / (1 - gamma)``, and
    ``Lambda``'s is ``|phi|^2 / (1 - gamma)``; an encoder whose features grow makes both
    grow with them (a moving target for the TD heads). Unit-norm features bound
    ``|psi| <= 1 / (1 - gamma)`` and ``tr(Lambda) <= 1 / (1 - gamma)``. ``"layer_norm"``
    is :class:`torch.nn.LayerNorm` (zero mean, unit variance, learned scale and shift).
    Put it after the encoder's activation.

    Args:
        kind (str): one of :data:`FEATURE_NORMS`.
        feature_dim (int): ``z`` (the layer norm's size).

    Examples:
        >>> import torch
        >>> norm = FeatureNorm("l2", 3)
        >>> norm(torch.tensor([[3.0, 0.0, 4.0]]))
        tensor([[0.6000, 0.0000, 0.8000]])
        >>> FeatureNorm("none", 3)(torch.ones(2, 3)).sum().item()
        6.0
        >>> FeatureNorm("batch", 3)
        Traceback (most recent call last):
        ...
        ValueError: phi_norm must be one of ('none', 'l2', 'layer_norm'), got 'batch'
    """

    def __init__(self, kind: str, feature_dim: int) -> None:
        super().__init__()
        self.kind = check_choice("phi_norm", kind, FEATURE_NORMS)
        z = check_int("feature_dim (z)", feature_dim, 1)
        self.layer_norm = nn.LayerNorm(z) if self.kind == "layer_norm" else None

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        if self.kind == "l2":
            return F.normalize(phi, dim=-1)  # all-zero features stay zero
        if self.layer_norm is not None:
            return self.layer_norm(phi)
        return phi

    def extra_repr(self) -> str:
        return repr(self.kind)
