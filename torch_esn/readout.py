"""The readout protocol, and the linear readout with its closed-form fit (eq. 3.10–3.11)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import nn

from . import checks
from .statistics import RidgeStatistics


@runtime_checkable
class ReadoutProtocol(Protocol):
    """What :class:`~torch_esn.ESN` needs of a readout; :class:`Readout` and
    :class:`~torch_esn.MixtureOfReadouts` implement it.

    - ``readout(z, v=None)`` → ŷ (..., O) for features z (..., F); ``v`` (..., D) are the
      gate features, read only when ``gated``;
    - ``fit(z, y, *, v=None, ridge=None, sample_weight=None)`` → self, a closed-form fit on
      the rows of z (B, T, F) and targets y (B, T, O);
    - ``gated``: whether ``v`` is needed; a gated readout has a ``gate`` whose
      ``in_features`` is the size D of v;
    - ``in_features``, ``out_features``, ``instances``.
    """

    in_features: int
    out_features: int
    instances: int
    gated: bool

    def __call__(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor: ...

    def fit(
        self,
        z: torch.Tensor,
        y: torch.Tensor,
        *,
        v: torch.Tensor | None = None,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
    ) -> ReadoutProtocol: ...


class LinearCoefficients:
    """The (E, F', O) coefficient view of a module with ``weight`` (E, O, F) and ``bias``
    (E, O) or None: the layout :meth:`RidgeStatistics.solve` returns, bias row last."""

    def coefficients(self) -> torch.Tensor:
        """The current (E, F', O) coefficients, bias row last."""
        parts = [self.weight.mT]
        if self.bias is not None:
            parts.append(self.bias.unsqueeze(1))
        return torch.cat(parts, dim=1)

    @torch.no_grad()
    def _copy_coefficients(self, coefficients: torch.Tensor) -> None:
        instances, outputs, features = self.weight.shape
        expected = (instances, features + (self.bias is not None), outputs)
        if not isinstance(coefficients, torch.Tensor) or tuple(coefficients.shape) != expected:
            got = (
                tuple(coefficients.shape)
                if isinstance(coefficients, torch.Tensor)
                else type(coefficients).__name__
            )
            bias = ", the bias row last" if self.bias is not None else ""
            raise ValueError(
                f"coefficients must have shape {expected} (instances, features"
                f"{' + 1' if self.bias is not None else ''}, outputs{bias}), got {got}"
            )
        self.weight.copy_(coefficients[:, : self.in_features].mT)
        if self.bias is not None:
            self.bias.copy_(coefficients[:, self.in_features])


class Readout(LinearCoefficients, nn.Module):
    r"""Linear readout :math:`\hat y = W z + c`, fitted in closed form or trained by gradient.

    .. math::

        W, c = \arg\min \sum_t w_t \|y_t - W z_t - c\|^2 + \lambda \|W\|_F^2

    solved from sufficient statistics (:class:`RidgeStatistics`) in float64
    (``solver_dtype``) whatever the dtype of ``z``: by Cholesky for λ > 0, by
    ``torch.linalg.lstsq`` (SVD, the minimum-norm solution) for λ = 0 or where Cholesky
    fails. The bias c is not penalised unless ``regularize_bias``. :meth:`fit` on zero rows
    is an error (the weights would be arbitrary); :meth:`fit_statistics` on an empty window
    gives the ridge solution of no data, zero.

    Shapes: ``z`` (B, ..., F) → ŷ (B, ..., O). With ``instances=E`` the module holds E
    independent readouts, weight (E, O, F) and bias (E, O); of a batch of B = k·E elements,
    element b uses readout b // k (as in :class:`Reservoir`), and ``fit`` solves the E
    problems (each pooling its k sequences) as one batched solve.

    Args:
        in_features: F. out_features: O.
        bias: learn the constant term c.
        instances: E, number of independent readouts.
        ridge: default λ ≥ 0 for :meth:`fit`.
        regularize_bias: penalise c as well (as ReservoirPy's ``Ridge`` does).
        solver_dtype: precision of the statistics and the solve.
        device, dtype: of the weights (default float32).
    """

    gated = False  # the readout protocol: v is not read

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        bias: bool = True,
        instances: int = 1,
        ridge: float = 0.0,
        regularize_bias: bool = False,
        solver_dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.in_features = checks.positive_int("in_features", in_features)
        self.out_features = checks.positive_int("out_features", out_features)
        self.instances = checks.positive_int("instances", instances)
        self.ridge = checks.finite_number("ridge", ridge, minimum=0.0)
        self.regularize_bias = bool(regularize_bias)
        self.solver_dtype = solver_dtype
        new = dict(
            device=checks.device("device", device),
            dtype=checks.floating_dtype("dtype", dtype or torch.get_default_dtype()),
        )
        self.weight = nn.Parameter(torch.zeros(instances, out_features, in_features, **new))
        self.bias = nn.Parameter(torch.zeros(instances, out_features, **new)) if bias else None

    def forward(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor:
        """ŷ = W z + c for z (..., F); ``v`` is ignored (the protocol's gate features)."""
        # No finiteness check: like nn.Linear, a forward pass maps NaN to NaN (closed loops
        # that diverge must be able to say so); fit checks its data.
        z = checks.tensor(
            "z", z, ndim=(1, 2, 3, 4), last=self.in_features, like=self.weight, finite=False
        )
        if self.instances == 1:
            y = z @ self.weight[0].mT
            return y if self.bias is None else y + self.bias[0]
        if z.ndim < 2:
            raise ValueError(
                f"z must have a leading batch dimension of size {self.instances} (one per "
                f"instance), got shape {tuple(z.shape)}"
            )
        checks.batch_for_instances("z", z.shape[0], self.instances)
        rows = z.reshape(self.instances, -1, self.in_features)
        y = torch.bmm(rows, self.weight.mT)
        if self.bias is not None:
            y = y + self.bias[:, None]
        return y.reshape(*z.shape[:-1], self.out_features)

    # ------------------------------------------------------------------ fitting
    def statistics(
        self, z: torch.Tensor, y: torch.Tensor, sample_weight: torch.Tensor | None = None
    ) -> RidgeStatistics:
        """Sufficient statistics of the rows (z (T, F) or (B, T, F), y (..., O))."""
        # Finiteness is checked once, in RidgeStatistics.from_data.
        z = checks.tensor("z", z, ndim=(2, 3), last=self.in_features, finite=False)
        y = checks.tensor("y", y, ndim=(2, 3), last=self.out_features, finite=False)
        if self.instances > 1 and z.ndim != 3:
            raise ValueError(
                f"z must be (B, T, F) with B = instances = {self.instances}, "
                f"got shape {tuple(z.shape)}"
            )
        return RidgeStatistics.from_data(
            z,
            y,
            sample_weight,
            instances=self.instances,
            bias=self.bias is not None,
            dtype=self.solver_dtype,
        )

    @torch.no_grad()
    def fit(
        self,
        z: torch.Tensor,
        y: torch.Tensor,
        *,
        v: torch.Tensor | None = None,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
    ) -> Readout:
        """Fit in closed form on the rows of z (T, F) or (B, T, F) and y; returns ``self``.
        ``v`` is ignored (the protocol's gate features)."""
        stats = self.statistics(z, y, sample_weight)
        if bool((stats.count <= 0).any()):
            empty = (stats.count <= 0).nonzero()[:, 0].tolist()
            raise ValueError(
                f"no rows (or only zero-weight rows) to fit readout instance(s) {empty[:8]} "
                f"(z has shape {tuple(z.shape)}): the fitted weights would be arbitrary"
            )
        return self.fit_statistics(stats, ridge=ridge)

    @torch.no_grad()
    def fit_statistics(
        self, stats: RidgeStatistics, *, ridge: float | None = None, standardize: bool = False
    ) -> Readout:
        """Fit from accumulated statistics (streaming or windowed fits); returns ``self``.
        ``standardize`` scales the ridge penalty by each feature's variance
        (:meth:`RidgeStatistics.solve`)."""
        expected = (self.instances, self.in_features + (self.bias is not None), self.out_features)
        if tuple(stats.cross.shape) != expected or stats.bias != (self.bias is not None):
            raise ValueError(
                f"stats do not belong to this readout: cross has shape "
                f"{tuple(stats.cross.shape)}, bias={stats.bias}; expected {expected}, "
                f"bias={self.bias is not None}"
            )
        lam = self.ridge if ridge is None else ridge
        coefficients = stats.solve(
            lam, regularize_bias=self.regularize_bias, standardize=standardize
        )
        self.set_coefficients(coefficients)
        return self

    @torch.no_grad()
    def set_coefficients(self, coefficients: torch.Tensor) -> None:
        """Load (E, F', O) coefficients as returned by :meth:`RidgeStatistics.solve`: one
        set per instance (none broadcast), the bias row last."""
        if isinstance(coefficients, torch.Tensor):
            coefficients = coefficients.to(self.weight)
        self._copy_coefficients(coefficients)

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, "
            f"bias={self.bias is not None}, instances={self.instances}, ridge={self.ridge}"
        )
