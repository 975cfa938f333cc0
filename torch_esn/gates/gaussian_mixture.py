"""Gaussian-mixture gate: EM responsibilities as soft weights (thesis ch. 7.1.3)."""

from __future__ import annotations

import math

import torch
from torch import nn

from .. import checks
from ._common import ActiveSet, mark_non_finite, problems, squared_norms
from .kmeans import KMeansGate

COVARIANCES = ("full", "diag", "spherical")


class GaussianMixtureGate(nn.Module):
    r"""Soft gate: responsibilities of a Gaussian mixture fitted by EM (ch. 7.1.3).

    .. math::  m_k(v) = \frac{\pi_k \mathcal N(v; \mu_k, \Sigma_k)}
                             {\sum_j \pi_j \mathcal N(v; \mu_j, \Sigma_j)}

    EM starts from the responsibilities of a :class:`KMeansGate` fit (as scikit-learn's
    ``init_params="kmeans"``) or from given parameters, adds ``reg_covar`` to the diagonal
    of every covariance, and stops when the mean log-likelihood changes by less than
    ``tol`` (scikit-learn's criterion and iteration order, so equal starting parameters give
    equal results). All instances run as one batched program.

    Args:
        num_components: K. in_features: D.
        covariance: ``"full"`` (E, K, D, D), ``"diag"`` (E, K, D) or ``"spherical"`` (E, K).
        instances: E. reg_covar, max_iter, tol: as scikit-learn. seed: for the k-means init.
    """

    hard = False

    def __init__(
        self,
        num_components: int,
        in_features: int,
        *,
        covariance: str = "full",
        instances: int = 1,
        reg_covar: float = 1e-6,
        max_iter: int = 100,
        tol: float = 1e-3,
        seed: int | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.num_components = checks.positive_int("num_components", num_components)
        self.in_features = checks.positive_int("in_features", in_features)
        self.covariance = checks.choice("covariance", covariance, COVARIANCES)
        self.instances = checks.positive_int("instances", instances)
        self.reg_covar = checks.finite_number("reg_covar", reg_covar, minimum=0.0)
        self.max_iter = checks.positive_int("max_iter", max_iter)
        self.tol = checks.finite_number("tol", tol, minimum=0.0)
        self.seed = seed
        E, K, D = instances, num_components, in_features
        new = dict(device=device, dtype=dtype or torch.get_default_dtype())
        shape = {"full": (E, K, D, D), "diag": (E, K, D), "spherical": (E, K)}[covariance]
        self.register_buffer("weights", torch.full((E, K), 1.0 / K, **new))
        self.register_buffer("means", torch.zeros(E, K, D, **new))
        self.register_buffer("precisions_cholesky", torch.ones(shape, **new))
        if covariance == "full":
            self.precisions_cholesky.copy_(torch.eye(D, **new).expand(shape))
        self.register_buffer("lower_bound", torch.full((E,), -math.inf, **new))
        self.register_buffer("n_iter", torch.zeros(E, dtype=torch.int64, device=device))
        self.register_buffer("fitted", torch.tensor(False, device=device))

    # ------------------------------------------------------------------ EM pieces
    @property
    def _parameters_now(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.weights, self.means, self.precisions_cholesky

    def _log_gaussian(self, v, params, v_squared=None) -> torch.Tensor:
        """log N(v_n; μ_k, Σ_k), (E, N, D) → (E, N, K). ``v_squared`` caches v∘v (diag)
        or ||v||² (spherical) across EM iterations."""
        _, mu, chol = params
        D = v.shape[-1]
        constant = D * math.log(2 * math.pi)
        if self.covariance == "full":
            log_det = torch.diagonal(chol, dim1=-2, dim2=-1).log().sum(-1)  # (E, K)
            squares = []
            for k in range(self.num_components):  # K is small; each term is one (E, N, D) bmm
                y = torch.baddbmm(-(mu[:, k : k + 1] @ chol[:, k]), v, chol[:, k])
                squares.append(torch.linalg.vector_norm(y, dim=-1).square())
            mahalanobis = torch.stack(squares, -1)
        else:
            if v_squared is None:
                v_squared = self._squares(v)
            precision = chol.square()
            if self.covariance == "diag":
                log_det = chol.log().sum(-1)
                offset = (mu.square() * precision).sum(-1)[:, None]
                mahalanobis = torch.baddbmm(offset, v, (mu * precision).mT, alpha=-2)
                mahalanobis = mahalanobis.baddbmm_(v_squared, precision.mT)
            else:
                log_det = D * chol.log()
                linear = torch.baddbmm(mu.square().sum(-1)[:, None], v, mu.mT, alpha=-2)
                mahalanobis = (linear + v_squared) * precision[:, None]
        return -0.5 * (constant + mahalanobis) + log_det[:, None]

    def _squares(self, v: torch.Tensor) -> torch.Tensor | None:
        if self.covariance == "diag":
            return v.square()
        if self.covariance == "spherical":
            return squared_norms(v)
        return None

    def _weighted_log_prob(self, v, params, v_squared=None) -> torch.Tensor:
        return self._log_gaussian(v, params, v_squared) + params[0].log()[:, None]

    def _m_step(self, v, resp, v_squared=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Maximum-likelihood (weights, means, precision Cholesky factors) given resp."""
        eps = 10 * torch.finfo(v.dtype).eps
        counts = resp.sum(1) + eps  # (E, K)
        means = (resp.mT @ v) / counts[..., None]
        D = v.shape[-1]
        if self.covariance == "full":
            factors = []
            eye = torch.eye(D, dtype=v.dtype, device=v.device)
            for k in range(self.num_components):
                diff = v - means[:, k : k + 1]
                cov = (resp[..., k : k + 1] * diff).mT @ diff / counts[:, k, None, None]
                factors.append(self._precision_cholesky_full(cov + self.reg_covar * eye))
            chol = torch.stack(factors, 1)
        else:
            if v_squared is None:
                v_squared = self._squares(v)
            second = (resp.mT @ v_squared) / counts[..., None]
            if self.covariance == "diag":
                variance = second - means.square() + self.reg_covar
            else:  # mean over features of the diagonal variance
                variance = (second[..., 0] / D - means.square().mean(-1)) + self.reg_covar
            chol = variance.clamp(min=torch.finfo(v.dtype).tiny).rsqrt()
        return counts / counts.sum(-1, keepdim=True), means, chol

    @staticmethod
    def _precision_cholesky_full(cov: torch.Tensor) -> torch.Tensor:
        factor, info = torch.linalg.cholesky_ex(cov)
        if bool(info.any()):
            raise ValueError(
                "a component's covariance is not positive definite (too few points or "
                "collapsed data); increase reg_covar"
            )
        eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device).expand_as(cov)
        return torch.linalg.solve_triangular(factor, eye, upper=False).mT

    @torch.no_grad()
    def set_parameters(
        self, weights: torch.Tensor, means: torch.Tensor, covariances: torch.Tensor
    ) -> None:
        """Load mixture parameters: weights (E, K) / (K,), means (E, K, D) / (K, D), and
        covariances in the shape of ``covariance``, with or without the E axis."""
        E, K, D = self.instances, self.num_components, self.in_features
        like = self.means
        self.weights.copy_(checks.tensor("weights", weights, ndim=(1, 2), last=K, like=like))
        self.means.copy_(checks.tensor("means", means, ndim=(2, 3), last=D, like=like))
        cov = checks.tensor("covariances", covariances, ndim=(1, 2, 3, 4), like=like)
        if self.covariance == "full":
            self.precisions_cholesky.copy_(self._precision_cholesky_full(cov.expand(E, K, D, D)))
        else:
            self.precisions_cholesky.copy_(cov.rsqrt().expand_as(self.precisions_cholesky))
        self.fitted.fill_(True)

    @torch.no_grad()
    def fit(
        self, v: torch.Tensor, init: dict[str, torch.Tensor] | None = None
    ) -> GaussianMixtureGate:
        """EM on v (N, D) or (E, N, D). ``init``: ``dict(weights=, means=, covariances=)``
        to start from instead of k-means. Returns ``self``."""
        v = problems("v", v, self.instances, self.in_features, self.means)
        v_squared = self._squares(v)
        if init is not None:
            self.set_parameters(**init)
        else:
            kmeans = KMeansGate(
                self.num_components,
                self.in_features,
                instances=self.instances,
                seed=self.seed,
                device=v.device,
                dtype=v.dtype,
            ).fit(v)
            for buffer, value in zip(
                self._parameters_now, self._m_step(v, kmeans(v), v_squared), strict=True
            ):
                buffer.copy_(value)
        E = v.shape[0]
        lower_bound = torch.full((E,), -math.inf, dtype=v.dtype, device=v.device)
        n_iter = torch.zeros(E, dtype=torch.int64, device=v.device)
        done = torch.zeros(E, dtype=torch.bool, device=v.device)
        work = ActiveSet(v) if v_squared is None else ActiveSet(v, v_squared)
        for _ in range(self.max_iter):  # each instance stops at its own convergence
            rows, squares, i = (
                work.data[0],
                work.data[1] if len(work.data) > 1 else None,
                work.index,
            )
            params = tuple(p[i] for p in self._parameters_now)
            log_prob = self._weighted_log_prob(rows, params, squares)
            log_norm = torch.logsumexp(log_prob, -1, keepdim=True)
            previous, current = lower_bound[i], log_norm.mean((1, 2))
            finished = done[i]
            lower_bound[i] = torch.where(finished, previous, current)
            updated = self._m_step(rows, (log_prob - log_norm).exp(), squares)
            for buffer, old, new in zip(self._parameters_now, params, updated, strict=True):
                mask = finished.view(-1, *[1] * (old.ndim - 1))
                buffer[i] = torch.where(mask, old, new)
            n_iter[i] += (~finished).long()
            done[i] = finished | ((current - previous).abs() < self.tol)
            if not work.update(~done):
                break
        self.lower_bound.copy_(lower_bound)
        self.n_iter.copy_(n_iter)
        self.fitted.fill_(True)
        return self

    def log_likelihood(self, v: torch.Tensor) -> torch.Tensor:
        """Mean log-likelihood per instance, (E,): scikit-learn's ``score``."""
        rows, _ = self._rows(v)
        return torch.logsumexp(self._weighted_log_prob(rows, self._parameters_now), -1).mean(-1)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        """Responsibilities m (..., K) for v (..., D); rows sum to one (NaN rows for
        non-finite features)."""
        rows, shape = self._rows(v)
        m = torch.softmax(self._weighted_log_prob(rows, self._parameters_now), -1)
        return mark_non_finite(rows, m).reshape(*shape, self.num_components)

    def _rows(self, v):
        checks.fitted(self, "this GaussianMixtureGate")
        return checks.instance_rows("v", v, self.instances, self.in_features, self.means)

    def extra_repr(self) -> str:
        return (
            f"num_components={self.num_components}, in_features={self.in_features}, "
            f"covariance={self.covariance!r}, instances={self.instances}"
        )
