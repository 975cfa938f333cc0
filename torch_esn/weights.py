"""Random reservoir weights: sparse draws and spectral-radius normalisation (SPEC §1, eq. 3.12)."""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

from . import _checks

DISTRIBUTIONS = ("binary", "uniform", "normal")

# Above this size the largest eigenvalue is found by ARPACK on the sparse matrix instead of a
# dense eigendecomposition (O(N^3) time, O(N^2) memory).
DENSE_EIGEN_LIMIT = 300


def sparse_random(
    rows: int,
    cols: int,
    density: float,
    distribution: str = "uniform",
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """A (rows, cols) float64 matrix with exactly ``round(density * rows * cols)`` nonzeros.

    Positions are drawn uniformly without replacement; values from ``distribution``:
    ``"binary"`` {−1, +1} (thesis ch. 5.1.3), ``"uniform"`` U[−1, 1] or ``"normal"`` N(0, 1).
    At least one entry is nonzero.
    """
    _checks.positive_int("rows", rows)
    _checks.positive_int("cols", cols)
    _checks.density("density", density)
    _checks.choice("distribution", distribution, DISTRIBUTIONS)
    count = max(1, round(density * rows * cols))
    positions = torch.randperm(rows * cols, generator=generator)[:count]
    if distribution == "binary":
        values = torch.randint(0, 2, (count,), generator=generator).to(torch.float64) * 2 - 1
    elif distribution == "uniform":
        values = torch.rand(count, generator=generator, dtype=torch.float64) * 2 - 1
    else:
        values = torch.randn(count, generator=generator, dtype=torch.float64)
    matrix = torch.zeros(rows * cols, dtype=torch.float64)
    matrix[positions] = values
    return matrix.view(rows, cols)


def spectral_radius(matrix: torch.Tensor) -> float:
    """Largest absolute eigenvalue |λ_max| of a square matrix.

    Dense eigendecomposition up to ``DENSE_EIGEN_LIMIT`` rows; above it, ARPACK
    (``scipy.sparse.linalg.eigs``) on the CSR form, which needs only sparse matrix-vector
    products, with a dense fallback should ARPACK not converge.
    """
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f"matrix must be square, got shape {tuple(matrix.shape)}")
    dense = matrix.detach().to("cpu", torch.float64)
    n = dense.shape[0]
    if n > DENSE_EIGEN_LIMIT:
        sparse = scipy.sparse.csr_matrix(dense.numpy())
        start = np.random.default_rng(0).standard_normal(n)  # fixed: results are reproducible
        try:
            values = scipy.sparse.linalg.eigs(
                sparse, k=1, which="LM", v0=start, tol=1e-10, return_eigenvectors=False
            )
            return float(np.abs(values).max())
        except scipy.sparse.linalg.ArpackNoConvergence:
            pass
    return float(torch.linalg.eigvals(dense).abs().max())
