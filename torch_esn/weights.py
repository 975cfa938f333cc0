"""Random reservoir weights: sparse draws and spectral-radius normalisation (thesis eq. 3.12).

A reservoir's fixed weights are drawn here as *bases*: a recurrent matrix W₀ scaled to unit
spectral radius, input weights V with entries in [−1, 1], and output-feedback weights. The
reservoir multiplies the bases by its coefficients (spectral radius α, input scale σ_in), so
those coefficients can be learnable while the random draw stays fixed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

from . import checks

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
    checks.positive_int("rows", rows)
    checks.positive_int("cols", cols)
    checks.density("density", density)
    checks.choice("distribution", distribution, DISTRIBUTIONS)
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


def spectral_radius_of(matrix: torch.Tensor) -> float:
    """Largest absolute eigenvalue |λ_max| of a square matrix.

    Dense eigendecomposition up to ``DENSE_EIGEN_LIMIT`` rows; above it, ARPACK
    (``scipy.sparse.linalg.eigs``) on the CSR form, which needs only sparse matrix-vector
    products, with a dense fallback should ARPACK not converge.
    """
    if not isinstance(matrix, torch.Tensor):
        raise TypeError(f"matrix must be a torch.Tensor, got {type(matrix).__name__}")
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


@dataclass
class ReservoirBases:
    """The random draw of E reservoirs, float64 on the CPU.

    Attributes:
        recurrent: (E, N, N) W₀ / |λ_max(W₀)|, unit spectral radius.
        input: (E, N, M') input weights V with entries in [−1, 1] (M' counts the bias input).
        feedback: (E, N, O) output-feedback weights, already scaled, or None.
    """

    recurrent: torch.Tensor
    input: torch.Tensor
    feedback: torch.Tensor | None


def draw_bases(
    hidden_size: int,
    input_columns: int,
    *,
    instances: int,
    density: float,
    distribution: str,
    input_density: float,
    feedback_size: int = 0,
    feedback_scale: float = 1.0,
    feedback_density: float = 1.0,
    seed: int | Sequence[int] | None = None,
    generator: torch.Generator | None = None,
) -> ReservoirBases:
    """Draw E independent reservoirs: instance e from its own generator (``seed + e``, or
    ``seed[e]``), so it equals a single reservoir drawn with that seed; or all instances in
    turn from one ``generator``. Per instance the order is W₀, V, then the feedback weights.

    Instances given the same seed share one draw (and one eigendecomposition): a search that
    evaluates many settings on the same reservoir seeds draws each seed once."""

    def draw(g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        unit = sparse_random(hidden_size, hidden_size, density, distribution, generator=g)
        radius = spectral_radius_of(unit)
        if radius < 1e-9:  # numerically nilpotent
            raise ValueError(
                f"the random recurrent matrix (hidden_size={hidden_size}, density={density}) "
                "is nilpotent (spectral radius 0); increase density or hidden_size"
            )
        inputs = sparse_random(hidden_size, input_columns, input_density, generator=g)
        feedback = None
        if feedback_size:
            w = sparse_random(hidden_size, feedback_size, feedback_density, generator=g)
            feedback = w * feedback_scale
        return unit / radius, inputs, feedback

    generators = instance_generators(seed, generator, instances)
    if generator is None:  # each instance has its own seed: draw each distinct seed once
        by_seed: dict[int, tuple] = {}
        for g in generators:
            if g.initial_seed() not in by_seed:
                by_seed[g.initial_seed()] = draw(g)
        draws = [by_seed[g.initial_seed()] for g in generators]
    else:
        draws = [draw(g) for g in generators]
    recurrent, inputs, feedback = (list(column) for column in zip(*draws, strict=True))
    feedback = [w for w in feedback if w is not None]
    return ReservoirBases(
        torch.stack(recurrent), torch.stack(inputs), torch.stack(feedback) if feedback else None
    )


def instance_generators(
    seed: int | Sequence[int] | None, generator: torch.Generator | None, instances: int
) -> list[torch.Generator]:
    """One generator per instance: ``seed + e``, ``seed[e]``, the shared ``generator``, or
    (neither given) consecutive seeds from torch's global generator."""
    if seed is not None and generator is not None:
        raise ValueError("give either seed or generator, not both")
    if generator is not None:
        return [generator] * instances
    if seed is None:
        start = int(torch.randint(0, 2**62, (1,)).item())
        seeds = [start + e for e in range(instances)]
    else:
        seeds = checks.seeds("seed", seed, instances)
    return [torch.Generator().manual_seed(s) for s in seeds]
