"""The batched linear algebra behind :class:`~torch_esn.RidgeStatistics`: designs and
instances in memory-bounded chunks, symmetric products that do not depend on how many
instances share a call (one thread, panels of the upper triangle), and aligned Cholesky
solves (the fused kernel's where it is built)."""

from __future__ import annotations

import functools

import numpy as np
import torch

from . import _native, checks
from .threads import threads


def instance_chunks(square: torch.Tensor, budget: int = 2**24):
    """Slices of the leading (instance) dimension of an (E, F, F) tensor holding about
    ``budget`` elements each (128 MB in float64)."""
    return slices(square.shape[0], square[0].numel(), budget)


def slices(instances: int, per_instance: int, budget: int) -> list[slice]:
    """Consecutive slices of ``instances`` holding about ``budget`` elements each, at
    ``per_instance`` elements an instance (at least one instance a slice)."""
    step = max(1, budget // max(1, per_instance))
    return [slice(start, min(instances, start + step)) for start in range(0, instances, step)]


def design_chunks(square: torch.Tensor, rows: int, budget: int = 2**23):
    """Slices of instances whose (rows, W) designs hold about ``budget`` elements each, and
    whose (W, W) products are within :func:`instance_chunks`'s bound."""
    width = square.shape[-1]
    return instance_chunks(square, budget * width // max(rows, width, 1))


def design(z, y, w, bias: bool, dtype, pad: int, centre=None) -> torch.Tensor:
    """The columns [z, 1, y, 0 …] (e, T, W') of a slice of instances in ``dtype`` (without
    the constant column when not ``bias``), less ``centre`` (e, W') if given, then scaled
    by √w: filled in place, so no converted copy of z or y exists beside it."""
    e, T, Fz = z.shape
    F = Fz + int(bias)
    width = F + y.shape[-1]
    m = torch.empty(e, T, width + pad, dtype=dtype, device=z.device)
    m[..., :Fz] = z
    if bias:
        m[..., Fz] = 1.0
    m[..., F:width] = y
    if pad:
        m[..., width:] = 0.0
    if centre is not None:
        m.sub_(centre.unsqueeze(1))
    if w is not None:
        m.mul_(w.to(dtype).sqrt().unsqueeze(-1))
    return m


# Doubles per row of padded systems and designs: 8 makes every instance's matrix in a batch
# start on a 64-byte boundary, like a matrix allocated alone.
ALIGN = 8


def aligned_system(gram, cross, diagonal) -> tuple[torch.Tensor, torch.Tensor]:
    """G + diag(d) and X padded to F'' = a multiple of ``ALIGN`` unknowns (F'' ≥ F').

    LAPACK (MKL) rounds differently on differently aligned matrices, and a batch of
    (F', F') matrices puts instance e at e·F'²·8 bytes: with F' odd, every other instance
    of a batch would be solved differently from the same problem alone. The padding
    unknowns are decoupled (zero off-diagonal, zero right-hand side, solution 0); their
    diagonal is the largest |diagonal| of the instance's system, so the system's largest
    singular value, and with it ``rcond``'s threshold, is unchanged."""
    *batch, F, outputs = cross.shape
    padded = -F % ALIGN + F
    system = gram.new_zeros(*batch, padded, padded)
    system[..., :F, :F] = gram
    diagonal_view = system.diagonal(dim1=-2, dim2=-1)
    diagonal_view[..., :F].add_(diagonal)
    if padded > F:
        scale = diagonal_view[..., :F].abs().amax(-1, keepdim=True)
        diagonal_view[..., F:] = torch.where(scale > 0, scale, 1.0)
    rhs = cross.new_zeros(*batch, padded, outputs)
    rhs[..., :F, :] = cross
    return system, rhs


def solve_chunk(gram, cross, diagonal, definite: bool, rcond: float) -> torch.Tensor:
    """(G + diag(d))⁻¹ X for a slice of instances: Cholesky when the system is definite,
    minimum-norm least squares where it is not (or where Cholesky fails)."""
    F = cross.shape[-2]
    system, cross = aligned_system(gram, cross, diagonal)
    failed = torch.ones(system.shape[:-2], dtype=torch.bool, device=system.device)
    solution = torch.empty_like(cross)
    if definite:
        with one_thread_on_cpu(system.device):
            factor, info = cholesky(system)
            # L Lᵀ s = X as two triangular solves: the same arithmetic as ``cholesky_solve``,
            # which runs ≈ 8× slower here for a few right-hand sides (each reads only the
            # triangle it is told to)
            half = torch.linalg.solve_triangular(factor, cross, upper=False)
            solution = torch.linalg.solve_triangular(factor.mT, half, upper=True)
        failed = info != 0
    if bool(failed.any()):
        # Per instance, so one ill-conditioned problem does not change how the others are
        # solved. LAPACK's SVD driver runs on the CPU (F' x F' only). A factorisation may
        # have overwritten the systems: those are built again.
        if definite:
            diagonal = diagonal.expand(gram.shape[:-1])[failed]
            system, cross = aligned_system(gram[failed], cross[failed, :F], diagonal)
        else:
            system, cross = system[failed], cross[failed]
        with one_thread_on_cpu("cpu"):
            rescued = torch.linalg.lstsq(
                system.cpu(), cross.cpu(), rcond=rcond, driver="gelsd"
            ).solution.to(solution)
        solution[failed] = rescued
    return solution[..., :F, :]


def cholesky(system: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The lower Cholesky factor L (a column-major view) of each symmetric system (…, n, n),
    read from its upper triangle, and LAPACK's info per system. On the CPU the factor is
    computed in ``system``'s own memory (:func:`torch_esn._native.cholesky_upper`: L's
    other triangle then holds the systems' old values, which the triangular solves never
    read); elsewhere by ``torch.linalg.cholesky_ex``, the same numbers."""
    if system.device.type == "cpu":
        info = _native.cholesky_upper(system)
        if info is not None:
            return system.mT, info
    return torch.linalg.cholesky_ex(system.mT)


def one_thread_on_cpu(device: torch.device | str):
    """LAPACK single-threaded on the CPU: its blocked Cholesky splits the work by thread
    count, so its rounding — and every trajectory a refit steers, e.g. a value function's —
    would otherwise depend on how many threads torch uses."""
    return threads(1 if torch.device(device).type == "cpu" else None)


# Column panels of this width: narrower panels save more of the lower triangle's work but
# run the product less efficiently (measured on one core: 0.61–0.69 of the full product's
# time for 400–800 columns at 64).
PANEL_WIDTH = 64


def upper_panels_product(m: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """mᵀm per instance, (E, rows, W) → ``out`` (E, W, W), exactly symmetric.

    A batched product has no ``syrk``: the full product computes both triangles. Here the
    upper triangle is computed in column panels, each panel's rows against the columns
    from its own on (≈ W²/2 + 32·W products per row instead of W²), and mirrored. Every
    panel is one batched product whose shape and strides depend on W and the rows, never
    on E, so an instance's result does not depend on the instances beside it. Within two
    panels (W ≤ 128) it is one product, mirrored the same way.
    """
    W = m.shape[-1]
    if W <= 2 * PANEL_WIDTH:
        torch.matmul(m.mT, m, out=out)
    else:
        for start in range(0, W, PANEL_WIDTH):
            stop = min(W, start + PANEL_WIDTH)
            out[:, start:stop, start:] = m[..., start:stop].mT @ m[..., start:]
    # a product's two triangles need not agree to the last bit (a single product's do not on
    # an AMD EPYC's MKL path, nor the panels' diagonal blocks): the upper one is mirrored
    return mirror_upper(out)


def mirror_upper(square: torch.Tensor) -> torch.Tensor:
    """Copy the upper triangle of each (…, F, F) matrix into its lower one, in place, a
    panel of ``PANEL_WIDTH`` columns at a time (a panel's transposed reads stay in cache);
    returns ``square``."""
    F = square.shape[-1]
    for start in range(0, F, PANEL_WIDTH):
        stop = min(F, start + PANEL_WIDTH)
        square[..., stop:, start:stop] = square[..., start:stop, stop:].mT
        panel = square[..., start:stop, start:stop]
        rows, columns = strict_upper(stop - start, square.device)
        panel[..., columns, rows] = panel[..., rows, columns]
    return square


@functools.lru_cache(maxsize=16)
def strict_upper(width: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The indices of a width × width matrix's strict upper triangle (rows, columns)."""
    rows, columns = torch.triu_indices(width, width, 1, device=device)
    return rows, columns


def symmetric_product(a: torch.Tensor) -> torch.Tensor:
    """aᵀa per instance, (E, rows, F) → (E, F, F).

    For one CPU problem, while torch runs on one thread, NumPy's ``a.T @ a`` is used: it
    calls BLAS ``syrk``, which does half the work of the general product torch's ``matmul``
    runs. With more torch threads torch's product is used instead: NumPy's BLAS keeps
    threads of its own spinning after each call, which then contend for the cores with
    torch's (on 2 cores, a (270, 1000) ridge fit ran 5× slower).
    """
    if (
        a.device.type == "cpu"
        and a.shape[0] == 1
        and not a.requires_grad
        and torch.get_num_threads() == 1
    ):
        matrix = a[0].numpy()
        with np.errstate(over="ignore", invalid="ignore"):  # inf/NaN as torch gives them
            product = matrix.T @ matrix
        return torch.from_numpy(product).unsqueeze(0)
    return a.mT @ a


def checked_rows(z, y, sample_weight, instances):
    """Reshape to (E, rows, ·) problems, checking shapes on the way."""
    z = checks.tensor("z", z, ndim=(2, 3))
    y = checks.tensor("y", y, ndim=(2, 3))
    if y.shape[:-1] != z.shape[:-1]:
        raise ValueError(
            f"y must have the leading shape of z {tuple(z.shape[:-1])}, got {tuple(y.shape)}"
        )
    if y.device != z.device:
        raise ValueError(f"y is on {y.device} but z is on {z.device}")
    w = sample_weight
    if w is not None:
        w = checks.tensor("sample_weight", w, ndim=z.ndim - 1)
        if w.shape != z.shape[:-1]:
            raise ValueError(
                f"sample_weight must have shape {tuple(z.shape[:-1])}, got {tuple(w.shape)}"
            )
        if bool((w < 0).any()):
            raise ValueError("sample_weight must be non-negative")
    if z.ndim == 2 or instances == 1:
        shape = (1, -1)
    else:
        checks.batch_for_instances("z", z.shape[0], instances)
        shape = (instances, -1)
    z = z.reshape(*shape, z.shape[-1])
    y = y.reshape(*shape, y.shape[-1])
    return z, y, None if w is None else w.reshape(shape)


def standardized_penalty(variance: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """The ridge penalty's diagonal for standardised features, λ per unit of mean squared
    error: n σ²_i (E, F) from the features' variances (E, F) and n (E, 1); a constant feature
    (σ² at rounding level) counts as σ² = 1, which keeps the system positive definite."""
    scale = variance.amax(-1, keepdim=True).clamp(min=torch.finfo(variance.dtype).tiny)
    constant = variance <= 1e-12 * scale  # rounding, not spread
    return count * torch.where(constant, 1.0, variance)


def dual_ridge(z: torch.Tensor, y: torch.Tensor, ridge: float, penalty: torch.Tensor | None):
    r"""Ridge coefficients with an unpenalised bias from the rows themselves, for problems
    with fewer rows than features:

    .. math:: \min_{\beta, c} \sum_t \|y_t - \beta^\top z_t - c\|^2
              + \lambda \sum_i D_i \|\beta_i\|^2

    is :math:`\beta = D^{-1/2} S^\top (S S^\top + \lambda I)^{-1} Y_c`,
    :math:`S = Z_c D^{-1/2}`, :math:`c = \bar y - \beta^\top \bar z` (:math:`Z_c, Y_c` the
    rows less their means): an (R, R) Cholesky solve in place of the (F + 1, F + 1) one of
    :meth:`~torch_esn.RidgeStatistics.solve`, the same minimiser.

    Args:
        z: (E, R, F) rows. y: (E, R, O) targets. ridge: λ > 0.
        penalty: D's diagonal, (E, F) or (F,), positive; None for standardised features,
            D = n σ² from the rows' own variances (:func:`standardized_penalty`).

    Returns:
        (E, F + 1, O) coefficients, the bias row last (as ``RidgeStatistics.solve``), or
        None where the system is not numerically definite (λ at rounding level of SSᵀ,
        whose rank is below R): then the primal solve, with its least-squares rescue.
    """
    mean_z, mean_y = z.mean(1, keepdim=True), y.mean(1, keepdim=True)
    scaled = z - mean_z  # centred here, scaled in place below: one (E, R, F) temporary
    if penalty is None:
        count = torch.full((z.shape[0], 1), z.shape[1], dtype=z.dtype, device=z.device)
        variance = torch.linalg.vector_norm(scaled, dim=1).square_() / z.shape[1]
        penalty = standardized_penalty(variance, count)
    root = penalty.sqrt().reshape(-1, 1, z.shape[-1])  # (E or 1, 1, F)
    scaled.div_(root)
    kernel = symmetric_product(scaled.mT)
    kernel.diagonal(dim1=-2, dim2=-1).add_(ridge)
    with one_thread_on_cpu(z.device):
        factor, info = torch.linalg.cholesky_ex(kernel)
        if bool((info != 0).any()):
            return None
        dual = torch.cholesky_solve(y - mean_y, factor)
    beta = (dual.mT @ scaled).mT / root.mT  # (O, F) rows: no transposed copy of S
    return torch.cat([beta, mean_y - mean_z @ beta], 1)
