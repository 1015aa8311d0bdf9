"""Packed storage of symmetric matrices (upper triangle, row-major).

``Lambda(s, a)`` is symmetric (it is a discounted sum of ``phi phi^T``), so the
Lambda head predicts only its ``z (z + 1) / 2`` upper-triangular entries. These
helpers pack and unpack such matrices and evaluate ``tr(A Lambda)`` straight from
the packed form, without building a ``z x z`` matrix per action:

.. math::

    \\operatorname{tr}(A\\Lambda) = \\sum_i A_{ii}\\Lambda_{ii}
        + \\sum_{i<j} (A_{ij} + A_{ji}) \\Lambda_{ij}

The packing order is the one of :func:`torch.triu_indices`: row 0 (``(0,0), (0,1),
..., (0,z-1)``), then row 1 from the diagonal, and so on.
"""

from __future__ import annotations

import math

import torch

from torchrl_sosf._validation import check_int

__all__ = [
    "packed_size",
    "feature_dim_from_packed",
    "triu_indices",
    "pack_symmetric",
    "unpack_symmetric",
    "packed_outer",
    "packed_trace_weights",
    "packed_trace",
    "packed_diagonal",
]

_INDEX_CACHE: dict[tuple[int, torch.device], tuple[torch.Tensor, torch.Tensor]] = {}
_FLAT_CACHE: dict[tuple[int, torch.device], tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}


def packed_size(feature_dim: int) -> int:
    """Number of entries of the packed upper triangle of a ``z x z`` matrix.

    Examples:
        >>> packed_size(8)
        36
        >>> packed_size(256)
        32896
    """
    feature_dim = check_int("feature_dim", feature_dim, 1)
    return feature_dim * (feature_dim + 1) // 2


def feature_dim_from_packed(size: int) -> int:
    """Inverse of :func:`packed_size`; raises if ``size`` is not triangular.

    Examples:
        >>> feature_dim_from_packed(36)
        8
    """
    z = (math.isqrt(8 * size + 1) - 1) // 2
    if z <= 0 or packed_size(z) != size:
        raise ValueError(f"packed size must be z*(z+1)/2 for a positive integer z, got {size}")
    return z


def triu_indices(feature_dim: int, device: torch.device | str | None = None):
    """Row and column indices of the packed entries (cached per size and device).

    Examples:
        >>> rows, cols = triu_indices(3)
        >>> rows.tolist(), cols.tolist()
        ([0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2])
    """
    device = torch.device("cpu") if device is None else torch.device(device)
    key = (feature_dim, device)
    if key not in _INDEX_CACHE:
        idx = torch.triu_indices(feature_dim, feature_dim, device=device)
        _INDEX_CACHE[key] = (idx[0], idx[1])
    return _INDEX_CACHE[key]


def _flat_indices(feature_dim: int, device: torch.device):
    """Flat indices of ``(i, j)`` and ``(j, i)`` in a ``z x z`` matrix for the packed
    entries, and the mask of the diagonal ones (cached per size and device)."""
    key = (feature_dim, torch.device(device))
    if key not in _FLAT_CACHE:
        rows, cols = triu_indices(feature_dim, device)
        _FLAT_CACHE[key] = (rows * feature_dim + cols, cols * feature_dim + rows, rows == cols)
    return _FLAT_CACHE[key]


def pack_symmetric(matrix: torch.Tensor) -> torch.Tensor:
    """Packs the upper triangle of ``matrix`` [..., z, z] into [..., z(z+1)/2].

    Examples:
        >>> m = torch.tensor([[1., 2.], [2., 3.]])
        >>> pack_symmetric(m)
        tensor([1., 2., 3.])
    """
    if matrix.ndim < 2 or matrix.shape[-1] != matrix.shape[-2]:
        raise ValueError(
            f"pack_symmetric expects a [..., z, z] tensor, got shape {tuple(matrix.shape)}"
        )
    rows, cols = triu_indices(matrix.shape[-1], matrix.device)
    return matrix[..., rows, cols]


def unpack_symmetric(packed: torch.Tensor) -> torch.Tensor:
    """Rebuilds the full symmetric matrix [..., z, z] from its packed form.

    Examples:
        >>> unpack_symmetric(torch.tensor([1., 2., 3.]))
        tensor([[1., 2.],
                [2., 3.]])
    """
    z = feature_dim_from_packed(packed.shape[-1])
    rows, cols = triu_indices(z, packed.device)
    out = packed.new_zeros(*packed.shape[:-1], z, z)
    out[..., rows, cols] = packed
    out[..., cols, rows] = packed
    return out


def packed_outer(phi: torch.Tensor) -> torch.Tensor:
    """Packed ``phi phi^T`` for features [..., z], without the full outer product.

    Examples:
        >>> packed_outer(torch.tensor([1., 2.]))
        tensor([1., 2., 4.])
    """
    rows, cols = triu_indices(phi.shape[-1], phi.device)
    # index_select: the same entries as phi[..., rows], several times faster on CPU
    return phi.index_select(-1, rows) * phi.index_select(-1, cols)


def packed_trace_weights(matrix: torch.Tensor) -> torch.Tensor:
    """Weights ``w`` such that ``tr(A Lambda) = <w, pack(Lambda)>`` for symmetric Lambda.

    ``w`` holds ``A_ii`` on the diagonal entries and ``A_ij + A_ji`` off it, so
    ``A`` itself need not be symmetric.

    Examples:
        >>> A = torch.tensor([[1., 2.], [3., 4.]])
        >>> packed_trace_weights(A)
        tensor([1., 5., 4.])
    """
    upper, lower, diagonal = _flat_indices(matrix.shape[-1], matrix.device)
    # (A + A^T)[i, j] = A_ij + A_ji for the packed (i, j), read from the flat matrix
    # (two index_selects instead of a z x z sum and a 2-d gather; the same values)
    flat = matrix.flatten(-2)
    weights = flat.index_select(-1, upper) + flat.index_select(-1, lower)
    # the diagonal of A + A^T counts A_ii twice
    return torch.where(diagonal, weights * 0.5, weights)


def packed_trace(matrix: torch.Tensor, packed: torch.Tensor) -> torch.Tensor:
    """``tr(A Lambda)`` for ``A`` [z, z] and packed symmetric ``Lambda`` [..., z(z+1)/2].

    One matrix-vector product over the packed entries: for ``N`` actions this
    costs ``N z(z+1)/2`` multiply-adds instead of ``N z^2`` (plus the memory of
    the unpacked matrices).

    Examples:
        >>> A = torch.randn(4, 4)
        >>> lam = torch.randn(3, 4, 4)
        >>> lam = lam @ lam.transpose(-1, -2)  # symmetric
        >>> dense = (A @ lam).diagonal(dim1=-2, dim2=-1).sum(-1)
        >>> torch.allclose(packed_trace(A, pack_symmetric(lam)), dense, atol=1e-5)
        True
    """
    return packed @ packed_trace_weights(matrix)


def packed_diagonal(packed: torch.Tensor) -> torch.Tensor:
    """Diagonal entries [..., z] of packed symmetric matrices [..., z(z+1)/2].

    Examples:
        >>> packed_diagonal(torch.tensor([1., 2., 3.]))
        tensor([1., 3.])
    """
    z = feature_dim_from_packed(packed.shape[-1])
    rows, cols = triu_indices(z, packed.device)
    return packed[..., rows == cols]
