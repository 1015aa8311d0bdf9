"""The second-order reward model ``r = phi^T o + beta phi^T A phi`` with ``A = L R^T``."""

from __future__ import annotations

import torch
from torch import nn

from torchrl_sosf._validation import check_int
from torchrl_sosf.modules.packed import packed_trace

__all__ = ["SecondOrderReward"]


class SecondOrderReward(nn.Module):
    """Second-order reward head of the paper (Eq. 1, Appendix B).

    ``r(phi) = phi^T o + beta * phi^T A phi`` with ``A = L R^T``, ``L, R`` of shape
    ``[z, f]``. ``beta = 0`` gives the linear successor-feature reward ``phi^T w``.

    Args:
        feature_dim (int): ``z``, the size of the features ``phi``.
        rank (int, optional): inner dimension ``f`` of the factorisation. ``None``
            (default) uses ``f = z``, so ``A = L R^T`` can be any ``z x z`` matrix.
        init_scale (float): standard deviation of the normal initialisation of
            ``o``, ``L`` and ``R``. Defaults to ``0.1``.

    Examples:
        >>> import torch
        >>> reward = SecondOrderReward(feature_dim=4, rank=2)
        >>> phi = torch.randn(10, 4)
        >>> reward(phi).shape
        torch.Size([10])
        >>> reward.matrix().shape
        torch.Size([4, 4])
        >>> torch.allclose(reward(phi, beta=0.0), phi @ reward.o)
        True
    """

    def __init__(self, feature_dim: int, rank: int | None = None, *, init_scale: float = 0.1):
        super().__init__()
        feature_dim = check_int("feature_dim (z)", feature_dim, 1)
        rank = feature_dim if rank is None else check_int("rank (f)", rank, 1)
        self.feature_dim = feature_dim
        self.rank = rank
        self.o = nn.Parameter(torch.randn(feature_dim) * init_scale)
        self.L = nn.Parameter(torch.randn(feature_dim, rank) * init_scale)
        self.R = nn.Parameter(torch.randn(feature_dim, rank) * init_scale)

    def matrix(self) -> torch.Tensor:
        """``A = L R^T`` of shape ``[z, z]``."""
        return self.L @ self.R.T

    def forward(self, phi: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """Predicted reward for features ``phi`` [..., z], shape [...]."""
        linear = phi @ self.o
        if beta == 0:
            return linear
        # phi^T L R^T phi = (phi L) . (phi R): O(z f) instead of O(z^2)
        quadratic = ((phi @ self.L) * (phi @ self.R)).sum(-1)
        return linear + beta * quadratic

    def value(self, psi: torch.Tensor, packed_lambda: torch.Tensor | None, beta: float = 1.0):
        """``Q = psi^T o + beta tr(A Lambda)`` from successor features (Eq. 2).

        Args:
            psi: successor features [..., z].
            packed_lambda: packed second moments [..., z(z+1)/2] or ``None`` when
                ``beta == 0``.
        """
        value = psi @ self.o
        if beta == 0:
            return value
        if packed_lambda is None:
            raise ValueError("packed_lambda is required when beta != 0")
        return value + beta * packed_trace(self.matrix(), packed_lambda)

    @torch.no_grad()
    def reset_constant_(self, value: float = 0.1) -> None:
        """Sets ``o``, ``L`` and ``R`` to a constant (transfer, Appendix E)."""
        self.o.fill_(value)
        self.L.fill_(value)
        self.R.fill_(value)

    def extra_repr(self) -> str:
        return f"feature_dim={self.feature_dim}, rank={self.rank}"
