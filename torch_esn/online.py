r"""Online readouts: recursive least squares and least mean squares, batched over instances.

Both implement the readout protocol (:class:`~torch_esn.readout.ReadoutProtocol`): ``fit``
runs their update over the rows in time order, and :meth:`update` takes one step — from
teacher-forced states, or inside a closed loop (FORCE learning, :meth:`torch_esn.ESN.run`
with ``targets``).

**RLS** (recursive least squares with forgetting factor β, P₀ = I/α), for rows
z̃ = [z, 1] arriving k at a time per instance (Woodbury's identity for a rank-k step):

.. math::

    S = \beta I_k + \tilde Z P \tilde Z^\top, \quad K = P \tilde Z^\top S^{-1}, \quad
    W \leftarrow W + K (Y - \tilde Z W), \quad P \leftarrow (P - K \tilde Z P) / \beta

With β = 1 it equals, after any rows, the ridge regression with penalty α on every
coefficient (bias included) — ``Readout(ridge=α, regularize_bias=True)`` — exactly in
exact arithmetic. **LMS** (least mean squares): W ← W + μ z̃ (y − W z̃)ᵀ, normalised by
1 + ‖z̃‖² if asked.

Shapes: ``z`` (B, F) per step or (B, T, F) sequences, B = k·E with element b using
instance b // k; weights (E, O, F) and bias (E, O) as :class:`~torch_esn.Readout`.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from . import checks
from .readout import LinearCoefficients


class _OnlineReadout(LinearCoefficients, nn.Module):
    gated = False

    def __init__(self, in_features, out_features, *, bias, instances, device, dtype) -> None:
        super().__init__()
        self.in_features = checks.positive_int("in_features", in_features)
        self.out_features = checks.positive_int("out_features", out_features)
        self.instances = checks.positive_int("instances", instances)
        new = dict(
            device=checks.device("device", device),
            dtype=checks.floating_dtype("dtype", dtype or torch.get_default_dtype()),
        )
        self.weight = nn.Parameter(torch.zeros(instances, out_features, in_features, **new))
        self.bias = nn.Parameter(torch.zeros(instances, out_features, **new)) if bias else None

    def forward(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor:
        """ŷ = W z + c for z (..., F); ``v`` is ignored (the protocol's gate features)."""
        rows, shape = checks.instance_rows("z", z, self.instances, self.in_features, self.weight)
        y = torch.bmm(rows, self.weight.mT)
        if self.bias is not None:
            y = y + self.bias[:, None]
        return y.reshape(*shape, self.out_features)

    def _rows(self, z, y):
        """One step's rows per instance: z (B, F), y (B, O) → (E, k, F'), (E, k, O)."""
        z = checks.tensor("z", z, ndim=2, last=self.in_features, like=self.weight)
        y = checks.tensor("y", y, ndim=2, last=self.out_features, like=self.weight)
        if y.shape[0] != z.shape[0]:
            raise ValueError(f"y has {y.shape[0]} rows but z has {z.shape[0]}")
        checks.batch_for_instances("z", z.shape[0], self.instances)
        E = self.instances
        z = z.reshape(E, -1, self.in_features)
        if self.bias is not None:
            z = torch.cat([z, torch.ones_like(z[..., :1])], -1)
        return z, y.reshape(E, -1, self.out_features)

    @torch.no_grad()
    def fit(
        self,
        z: torch.Tensor,
        y: torch.Tensor,
        *,
        v: torch.Tensor | None = None,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
    ):
        """Run :meth:`update` over the rows of z (B, T, F) / (T, F) and y in time order, from
        the current state (call :meth:`reset` first to start over); returns ``self``."""
        if sample_weight is not None:
            raise ValueError("online readouts take no sample_weight")
        if ridge is not None:
            raise ValueError("an online readout's regularisation is set at construction")
        z = checks.tensor("z", z, ndim=(2, 3), last=self.in_features)
        y = checks.tensor("y", y, ndim=(2, 3), last=self.out_features)
        if z.ndim == 2:
            z, y = z.unsqueeze(0), y.unsqueeze(0)
        if y.shape[:-1] != z.shape[:-1]:
            raise ValueError(
                f"y must have the leading shape of z {tuple(z.shape[:-1])}, got {tuple(y.shape)}"
            )
        for t in range(z.shape[1]):
            self.update(z[:, t], y[:, t])
        return self


class RLSReadout(_OnlineReadout):
    """Recursive least squares readout (module docstring), batched over instances.

    Args:
        in_features: F. out_features: O. bias: learn the constant term.
        instances: E. alpha: P₀ = I/α, the ridge penalty the recursion starts from.
        forgetting: β ∈ (0, 1]; rows t steps old weigh β^t (1: ordinary least squares).
            With β < 1 a direction no row excites grows in P as β^(−t) until it overflows:
            P is bounded by ``max_gain`` · P₀ (each instance's P scaled back when its
            largest diagonal entry passes ``max_gain / alpha``, with a warning the first
            time), which changes nothing while every direction is excited.
        max_gain: that bound (None: unbounded).
        solver_dtype: precision of P and the coefficients (float64 by default).
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        bias: bool = True,
        instances: int = 1,
        alpha: float = 1.0,
        forgetting: float = 1.0,
        max_gain: float | None = 1e8,
        solver_dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__(
            in_features, out_features, bias=bias, instances=instances, device=device, dtype=dtype
        )
        self.alpha = checks.finite_number("alpha", alpha)
        if self.alpha <= 0:
            raise ValueError(f"alpha must be positive (P₀ = I/alpha), got {alpha}")
        if not 1.0 / self.alpha < torch.finfo(solver_dtype).max:
            raise ValueError(
                f"alpha must give a finite P₀ = I/alpha in {solver_dtype}, got {alpha} "
                f"(1/alpha = {1.0 / self.alpha:g})"
            )
        if max_gain is not None and not checks.finite_number("max_gain", max_gain) >= 1:
            raise ValueError(f"max_gain must be a number >= 1 or None, got {max_gain!r}")
        self.max_gain = None if max_gain is None else float(max_gain)
        self._warned_gain = False
        self.forgetting = checks.finite_number("forgetting", forgetting)
        if not 0 < self.forgetting <= 1:
            raise ValueError(f"forgetting must lie in (0, 1], got {forgetting}")
        self.solver_dtype = solver_dtype
        F = in_features + bias
        self.register_buffer(
            "P", torch.eye(F, dtype=solver_dtype, device=self.weight.device).repeat(instances, 1, 1)
        )
        self.register_buffer(
            "theta",
            torch.zeros(instances, F, out_features, dtype=solver_dtype, device=self.weight.device),
        )
        self.reset()

    @torch.no_grad()
    def reset(self) -> None:
        """Back to P₀ = I/α and zero coefficients."""
        F = self.P.shape[-1]
        self.P.copy_(torch.eye(F, dtype=self.P.dtype, device=self.P.device) / self.alpha)
        self.theta.zero_()
        self._copy_coefficients(self.theta)

    @torch.no_grad()
    def update(self, z: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """One RLS step on rows z (B, F), targets y (B, O); returns the a-priori errors
        y − ŷ (B, O) (before the step)."""
        Z, Y = self._rows(z, y)
        Z, Y = Z.to(self.solver_dtype), Y.to(self.solver_dtype)
        P, beta = self.P, self.forgetting
        PZt = P @ Z.mT  # (E, F', k)
        S = Z @ PZt
        S.diagonal(dim1=-2, dim2=-1).add_(beta)
        K = torch.linalg.solve(S, PZt.mT).mT  # P Zᵀ S⁻¹, S symmetric
        error = Y - Z @ self.theta
        self.theta += K @ error
        P -= K @ PZt.mT
        P.copy_((P + P.mT) / (2 * beta))  # keep it symmetric against rounding
        if self.max_gain is not None and beta < 1:
            self._bound_gain(P)
        self._copy_coefficients(self.theta)
        return error.reshape(-1, self.out_features).to(self.weight)

    def _bound_gain(self, P: torch.Tensor) -> None:
        """Scale back each instance's P whose largest diagonal entry passed
        ``max_gain / alpha`` (directions no row excites, grown as β^(−t))."""
        bound = self.max_gain / self.alpha
        largest = P.diagonal(dim1=-2, dim2=-1).amax(-1)  # (E,)
        over = largest > bound
        if not bool(over.any()):
            return
        if not self._warned_gain:
            warnings.warn(
                f"RLSReadout: P passed {bound:g} (max_gain / alpha) in "
                f"{int(over.sum())} instance(s): a direction of the features is not excited "
                "while forgetting < 1; P is scaled back to that bound",
                RuntimeWarning,
                stacklevel=3,
            )
            self._warned_gain = True
        scale = torch.where(over, bound / largest, torch.ones_like(largest))
        P.mul_(scale[:, None, None])


class LMSReadout(_OnlineReadout):
    """Least-mean-squares readout: W ← W + μ z̃ (y − ŷ)ᵀ per row, batched over instances.

    Args:
        rate: μ. normalize: divide by 1 + ‖z̃‖² (normalised LMS), so that one μ < 2 is stable
            whatever the scale of z.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        bias: bool = True,
        instances: int = 1,
        rate: float = 0.01,
        normalize: bool = True,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__(
            in_features, out_features, bias=bias, instances=instances, device=device, dtype=dtype
        )
        self.rate = checks.finite_number("rate", rate)
        if self.rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        self.normalize = bool(normalize)

    @torch.no_grad()
    def reset(self) -> None:
        self.weight.zero_()
        if self.bias is not None:
            self.bias.zero_()

    @torch.no_grad()
    def update(self, z: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """One LMS step on rows z (B, F), targets y (B, O); returns the errors (B, O)."""
        Z, Y = self._rows(z, y)
        theta = self.coefficients()
        error = Y - Z @ theta  # (E, k, O)
        scale = self.rate
        if self.normalize:
            scale = self.rate / (1.0 + Z.square().sum(-1, keepdim=True))
        self._copy_coefficients(theta + Z.mT @ (scale * error))
        return error.reshape(-1, self.out_features)
