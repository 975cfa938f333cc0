"""Batched pieces shared by the gates: fitting problems, distances, the active set."""

from __future__ import annotations

import torch

from .. import checks


def problems(name: str, v: object, instances: int, features: int, like: torch.Tensor):
    """v (N, D) or (E, N, D) as (E, N, D) fitting problems; finite values only."""
    v = checks.tensor(name, v, ndim=(2, 3), last=features, like=like)
    if v.ndim == 2 or instances == 1:
        return v.reshape(1, -1, features)
    checks.batch_for_instances(name, v.shape[0], instances)
    return v


def mark_non_finite(rows: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Gate weights m (E, N, K) with NaN on the rows whose features (E, N, D) are not all
    finite: a diverged input gets no component rather than an arbitrary one."""
    if checks.all_finite(rows):
        return m
    bad = ~torch.isfinite(rows).all(-1, keepdim=True)
    return m.masked_fill(bad, float("nan"))


def squared_norms(v: torch.Tensor) -> torch.Tensor:
    """||v_n||², (E, N, D) → (E, N, 1), without an (E, N, D) temporary."""
    return torch.linalg.vector_norm(v, dim=-1, keepdim=True).square()


def squared_distances(
    v: torch.Tensor, centers: torch.Tensor, v_norms: torch.Tensor | None = None
) -> torch.Tensor:
    """||v_n − c_j||², (E, N, D) × (E, J, D) → (E, N, J), clamped at 0."""
    norms = squared_norms(v) if v_norms is None else v_norms
    return (center_scores(v, centers) + norms).clamp_(min=0)


def center_scores(v: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
    """||c_j||² − 2 v_n·c_j: the squared distance less ||v_n||², which argmin ignores.
    (A plain product with −2c, then the norms added, runs faster than ``baddbmm``'s
    scaled form on a CPU; the scaling by −2 is exact.)"""
    return torch.matmul(v, (-2 * centers).mT).add_(centers.square().sum(-1)[:, None])


def mean_feature_variance(v: torch.Tensor, v_norms: torch.Tensor) -> torch.Tensor:
    r"""The mean over features of each problem's variance, (E, N, D) → (E,) float64:
    :math:`\frac1D\big(\frac1N\sum_n\|v_n\|^2 - \|\bar v\|^2\big)` from the row norms
    (E, N, 1), one cheap pass instead of a reduction over rows. Where the mean dominates
    the spread, the difference loses its digits, and the exact two-pass variance is taken."""
    squares = v_norms.double().sum((1, 2)) / v.shape[1]
    mean_square = v.mean(1).double().square().sum(-1)
    variance = (squares - mean_square) / v.shape[2]
    lossy = variance * 1e3 < mean_square / v.shape[2]
    if bool(lossy.any()):
        exact = v[lossy].var(dim=1, unbiased=False).mean(-1).double()
        variance = variance.masked_scatter(lossy, exact)
    return variance


class ActiveSet:
    """The problems of a batched iterative fit that have not converged yet.

    Converged problems must stop changing (each equals its own separate fit), and they
    should stop costing: the data is re-gathered for the active problems whenever a
    quarter of those gathered last have finished, so the copies add at most four passes
    over the data in total (an iteration reads it about twice).
    """

    def __init__(self, *data: torch.Tensor) -> None:
        self.full = data
        self.data = data
        self.index = torch.arange(data[0].shape[0], device=data[0].device)

    def update(self, active: torch.Tensor) -> bool:
        """``active``: (E,) mask over all problems. Returns whether any is left."""
        remaining = active.nonzero().squeeze(-1)
        if remaining.numel() == 0:
            return False
        if remaining.numel() <= (3 * self.index.numel()) // 4:
            self.index = remaining
            self.data = tuple(t.index_select(0, remaining) for t in self.full)
        return True
