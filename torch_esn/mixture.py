r"""Mixture of readouts (thesis ch. 7): K local linear readouts blended by a gate.

.. math::  \hat y(t) = \sum_{k=1}^K m_k(t)\,(W_k z(t) + c_k), \qquad m(t) = M(v(t))
           \qquad\text{(eq. 7.1)}

The gate M (:mod:`torch_esn.gates`) is fitted first on the gate features v, the readouts
second (ch. 7.1.2). :class:`MixtureOfReadouts` implements the readout protocol
(:class:`~torch_esn.readout.ReadoutProtocol`) with ``gated = True``.
"""

from __future__ import annotations

import torch
from torch import nn

from . import checks
from .gates import GaussianMixtureGate, KMeansGate
from .readout import Readout
from .statistics import RidgeStatistics


class MixtureOfReadouts(nn.Module):
    r"""K linear readouts blended by a gate (eq. 7.1), fitted by weighted regressions (7.3).

    .. math::  \hat y(t) = \sum_k m_k(t)\,(W_k z(t) + c_k)

    ``fit(z, y, v=...)`` fits the gate on v, then readout k on the rows weighted by the
    gate: eq. 7.3 scales row t by :math:`m_k(t)`, which weights its squared error by
    :math:`m_k(t)^2` (``weighting="squared"``, the default, as printed); a
    mixture-of-experts M-step weights it by :math:`m_k(t)` (``weighting="linear"``). For a
    hard gate the two coincide: readout k is the regression on cluster k's rows.

    A component whose total row weight is below ``min_weight`` (default: the number of
    coefficients, F + 1, i.e. too few rows to determine them) uses the global readout fitted
    on all rows instead, so empty or tiny clusters never give NaN or wild weights.
    ``fallback`` (E, K) records which did.

    Shapes: z (B, T, F) or (T, F); v (B, T, D) or (T, D); ŷ (..., O). ``instances`` comes
    from the gate; readout weights are (E, K, O, F).
    """

    gated = True  # the readout protocol: forward and fit read the gate features v

    def __init__(
        self,
        gate: KMeansGate | GaussianMixtureGate,
        in_features: int,
        out_features: int,
        *,
        bias: bool = True,
        ridge: float = 0.0,
        weighting: str = "squared",
        min_weight: float | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(gate, nn.Module) or not hasattr(gate, "hard"):
            raise TypeError(f"gate must be a gate module (torch_esn.gates), got {gate!r}")
        self.gate = gate
        self.num_components = gate.num_components
        self.instances = gate.instances
        self.in_features = checks.positive_int("in_features", in_features)
        self.out_features = checks.positive_int("out_features", out_features)
        self.weighting = checks.choice("weighting", weighting, ("squared", "linear"))
        self.min_weight = float(in_features + bias) if min_weight is None else float(min_weight)
        E, K = self.instances, self.num_components
        # One Readout with E·K instances: row block e·K + k is component k of instance e.
        self.experts = Readout(
            in_features,
            out_features,
            bias=bias,
            instances=E * K,
            ridge=ridge,
            device=device,
            dtype=dtype,
        )
        self.register_buffer("fallback", torch.zeros(E, K, dtype=torch.bool, device=device))

    @property
    def ridge(self) -> float:
        return self.experts.ridge

    def expert_outputs(self, z: torch.Tensor) -> torch.Tensor:
        """Every component's prediction W_k z + c_k, (..., K, O)."""
        E, K, F = self.instances, self.num_components, self.in_features
        rows, shape = checks.instance_rows("z", z, E, F, self.experts.weight)
        w = self.experts.weight.view(E, K, self.out_features, F)
        out = torch.einsum("enf,ekof->enko", rows, w)
        if self.experts.bias is not None:
            out = out + self.experts.bias.view(E, 1, K, self.out_features)
        return out.reshape(*shape, K, self.out_features)

    def forward(
        self, z: torch.Tensor, v: torch.Tensor | None = None, m: torch.Tensor | None = None
    ) -> torch.Tensor:
        """ŷ (..., O) for z (..., F), gated by ``m`` (..., K) or by ``gate(v)``."""
        if m is None:
            if v is None:
                raise ValueError(
                    "a MixtureOfReadouts needs its gate features v (..., D), or the gate "
                    "output m (..., K)"
                )
            v = checks.tensor("v", v, ndim=(1, 2, 3, 4), last=self.gate.in_features, finite=False)
            if v.shape[:-1] != z.shape[:-1]:
                raise ValueError(
                    f"v must have the leading shape of z {tuple(z.shape[:-1])}, "
                    f"got {tuple(v.shape)}"
                )
            m = self.gate(v)
        elif m.shape != (*z.shape[:-1], self.num_components):
            raise ValueError(
                f"m must have shape {(*z.shape[:-1], self.num_components)}, got {tuple(m.shape)}"
            )
        return (m.unsqueeze(-1) * self.expert_outputs(z)).sum(-2)

    @torch.no_grad()
    def fit(
        self,
        z: torch.Tensor,
        y: torch.Tensor,
        *,
        v: torch.Tensor | None = None,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
        fit_gate: bool = True,
    ) -> MixtureOfReadouts:
        """Fit the gate on v (unless ``fit_gate=False``), then the K readouts; ``self``."""
        z = checks.tensor("z", z, ndim=(2, 3), last=self.in_features)
        y = checks.tensor("y", y, ndim=(2, 3), last=self.out_features)
        if v is None:
            raise ValueError("a MixtureOfReadouts is fitted with its gate features v")
        v = checks.tensor("v", v, ndim=(2, 3), last=self.gate.in_features)
        for name, t in (("y", y), ("v", v)):
            if t.shape[:-1] != z.shape[:-1]:
                raise ValueError(
                    f"{name} must have the leading shape of z {tuple(z.shape[:-1])}, "
                    f"got {tuple(t.shape)}"
                )
        if self.instances > 1 and z.ndim != 3:
            raise ValueError(f"z must be (B, T, F) with B = instances = {self.instances}")
        if z.shape[-2] == 0:
            raise ValueError(f"no rows to fit (z has shape {tuple(z.shape)})")
        if sample_weight is not None:
            sample_weight = checks.tensor("sample_weight", sample_weight, ndim=z.ndim - 1)
            if sample_weight.shape != z.shape[:-1]:
                raise ValueError(
                    f"sample_weight must have shape {tuple(z.shape[:-1])}, "
                    f"got {tuple(sample_weight.shape)}"
                )
        if fit_gate:
            self.gate.fit(v)
        E, K = self.instances, self.num_components
        rows = lambda t: t.reshape(E, -1, t.shape[-1])  # noqa: E731 - (E, T, ·) problems
        z, y = rows(z), rows(y)
        w = None if sample_weight is None else sample_weight.reshape(E, -1)
        m = rows(self.gate(v))
        if self.gate.hard:
            stats = self._cluster_statistics(z, y, w, m.argmax(-1))
        else:
            gate_weight = m.square() if self.weighting == "squared" else m
            if w is not None:
                gate_weight = gate_weight * w.unsqueeze(-1)
            stats = _stack([self._statistics(z, y, gate_weight[..., k]) for k in range(K)])
        lam = self.experts.ridge if ridge is None else ridge
        coefficients = stats.solve(lam)  # (E, K, F', O)
        fallback = stats.count < self.min_weight  # (E, K)
        if bool(fallback.any()):
            global_fit = self._statistics(z, y, w).solve(lam)  # (E, F', O)
            coefficients = torch.where(fallback[..., None, None], global_fit[:, None], coefficients)
        self.experts.set_coefficients(coefficients.flatten(0, 1))
        self.fallback.copy_(fallback)
        return self

    def _statistics(self, z, y, weight) -> RidgeStatistics:
        return RidgeStatistics.from_data(
            z,
            y,
            weight,
            instances=z.shape[0],
            bias=self.experts.bias is not None,
            dtype=self.experts.solver_dtype,
        )

    def _cluster_statistics(self, z, y, w, labels) -> RidgeStatistics:
        """Statistics of each cluster's own rows: the rows are gathered by label into
        (E·K, n_max) problems padded with zero-weight rows, so the work is that of one plain
        fit (times n_max·K / T for unbalanced clusters), not K fits."""
        E, T = labels.shape
        K = self.num_components
        order = torch.argsort(labels, dim=1, stable=True)
        sorted_labels = labels.gather(1, order)
        counts = nn.functional.one_hot(labels, K).sum(1)  # (E, K)
        starts = counts.cumsum(1) - counts
        rank = torch.arange(T, device=labels.device) - starts.gather(1, sorted_labels)
        width = max(int(counts.max()), 1)
        index = torch.full((E, K, width), T, dtype=torch.int64, device=labels.device)  # T: pad row
        index[torch.arange(E, device=labels.device)[:, None], sorted_labels, rank] = order
        index = index.view(E, K * width, 1)

        def gather(t):
            padded = torch.cat([t, t.new_zeros(E, 1, t.shape[-1])], 1)
            return padded.gather(1, index.expand(-1, -1, t.shape[-1])).view(E * K, width, -1)

        weight = z.new_ones(E, T) if w is None else w
        weight = torch.cat([weight, weight.new_zeros(E, 1)], 1).gather(1, index[..., 0])
        stats = self._statistics(gather(z), gather(y), weight.view(E * K, width))
        return _unflatten(stats, E, K)

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, "
            f"num_components={self.num_components}, instances={self.instances}, "
            f"weighting={self.weighting!r}"
        )


_FIELDS = ("gram", "cross", "target_power", "count")


def _stack(per_component: list[RidgeStatistics]) -> RidgeStatistics:
    """K statistics of (E, ·) problems → one of (E, K, ·) problems."""
    return RidgeStatistics(
        *(torch.stack([getattr(s, name) for s in per_component], 1) for name in _FIELDS),
        per_component[0].bias,
    )


def _unflatten(stats: RidgeStatistics, E: int, K: int) -> RidgeStatistics:
    return RidgeStatistics(
        *(getattr(stats, name).unflatten(0, (E, K)) for name in _FIELDS), stats.bias
    )
