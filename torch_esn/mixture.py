"""Mixture of readouts (thesis ch. 7): unsupervised gates and K local linear readouts.

.. math::  \\hat y(t) = \\sum_{k=1}^K m_k(t)\\,(W_k z(t) + c_k), \\qquad m(t) = M(v(t))
           \\qquad\\text{(eq. 7.1)}

The gate M is fitted first on the gate features v (the echo state, a delay embedding, or
any tensor), the readouts second (ch. 7.1.2). Every gate holds ``instances`` independent
models, one per reservoir instance, fitted as one batched tensor program.

Shapes: gate features v are (N, D), or (E, N, D) with E = ``instances`` (with one instance
a leading batch is pooled); gate outputs m are (..., K).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from . import _checks
from .readout import Readout
from .statistics import RidgeStatistics

COVARIANCES = ("full", "diag", "spherical")


def _problems(name: str, v: torch.Tensor, instances: int, features: int, like: torch.Tensor):
    """v as (E, N, D) fitting problems."""
    v = _checks.tensor(name, v, ndim=(2, 3), last=features, like=like)
    if v.ndim == 2 or instances == 1:
        return v.reshape(1, -1, features)
    _checks.batch_for_instances(name, v.shape[0], instances)
    return v


def _per_instance(name: str, v: torch.Tensor, instances: int, features: int, like: torch.Tensor):
    """v (B, ..., D) → (E, rows, D) for evaluation, and the leading shape to restore."""
    v = _checks.tensor(name, v, ndim=(1, 2, 3, 4), last=features, like=like, finite=False)
    if instances == 1:
        return v.reshape(1, -1, features), v.shape[:-1]
    if v.ndim < 2:
        raise ValueError(f"{name} needs a leading batch of {instances} instances")
    _checks.batch_for_instances(name, v.shape[0], instances)
    return v.reshape(instances, -1, features), v.shape[:-1]


def _squared_norms(v: torch.Tensor) -> torch.Tensor:
    """||v_n||², (E, N, D) → (E, N, 1), without an (E, N, D) temporary."""
    return torch.linalg.vector_norm(v, dim=-1, keepdim=True).square()


def _squared_distances(
    v: torch.Tensor, centers: torch.Tensor, v_norms: torch.Tensor | None = None
) -> torch.Tensor:
    """||v_n − c_j||², (E, N, D) × (E, J, D) → (E, N, J), clamped at 0."""
    norms = _squared_norms(v) if v_norms is None else v_norms
    return (_center_scores(v, centers) + norms).clamp_(min=0)


def _center_scores(v: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
    """||c_j||² − 2 v_n·c_j: the squared distance less ||v_n||², which argmin ignores."""
    return torch.baddbmm(centers.square().sum(-1)[:, None], v, centers.mT, alpha=-2)


class _ActiveSet:
    """The problems of a batched iterative fit that have not converged yet.

    Converged problems must stop changing (each equals its own separate fit), and they
    should stop costing: the data is re-gathered for the active problems whenever half of
    them have finished, so the copies add at most one pass over the data in total.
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
        if remaining.numel() <= self.index.numel() // 2:
            self.index = remaining
            self.data = tuple(t.index_select(0, remaining) for t in self.full)
        return True


class KMeansGate(nn.Module):
    r"""Hard gate: :math:`m_k(t) = 1` for the nearest of K centres, else 0 (ch. 7.1.4).

    ``fit`` runs k-means++ seeding (Arthur & Vassilvitskii 2007, one candidate per draw)
    and Lloyd iterations until the squared centre shift is at most ``tol`` times the mean
    feature variance (scikit-learn's criterion), for ``n_init`` restarts, keeping the one
    of lowest inertia per instance. All instances and restarts run as one batched program.
    A cluster that loses all its points keeps its previous centre (scikit-learn instead
    moves it to a far point).

    Args:
        num_components: K. in_features: D, the size of v.
        instances: E, independent gates.
        n_init: restarts; max_iter: Lloyd iterations per restart; tol: relative tolerance.
        seed: seeds the k-means++ draws (``torch.Generator``).
    """

    hard = True  # one-hot outputs: readouts are fitted on each cluster's own rows

    def __init__(
        self,
        num_components: int,
        in_features: int,
        *,
        instances: int = 1,
        n_init: int = 1,
        max_iter: int = 300,
        tol: float = 1e-4,
        seed: int | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.num_components = _checks.positive_int("num_components", num_components)
        self.in_features = _checks.positive_int("in_features", in_features)
        self.instances = _checks.positive_int("instances", instances)
        self.n_init = _checks.positive_int("n_init", n_init)
        self.max_iter = _checks.positive_int("max_iter", max_iter)
        self.tol = _checks.finite_number("tol", tol, minimum=0.0)
        self.seed = seed
        new = dict(device=device, dtype=dtype or torch.get_default_dtype())
        self.register_buffer("centers", torch.zeros(instances, num_components, in_features, **new))
        self.register_buffer("inertia", torch.full((instances,), math.inf, **new))
        self.register_buffer("n_iter", torch.zeros(instances, dtype=torch.int64, device=device))

    @torch.no_grad()
    def fit(self, v: torch.Tensor, init: torch.Tensor | None = None) -> KMeansGate:
        """Fit on v (N, D) or (E, N, D); ``init`` (K, D) or (E, K, D) replaces k-means++
        (with one restart). Returns ``self``."""
        v = _problems("v", v, self.instances, self.in_features, self.centers)
        E, N, D = v.shape
        K = self.num_components
        if N < K:
            raise ValueError(f"v has {N} rows per instance, fewer than num_components={K}")
        if init is not None:
            init = _checks.tensor("init", init, ndim=(2, 3), last=D, like=self.centers)
            centers = init.expand(E, K, D).reshape(E, 1, K, D).clone()
        else:
            centers = self._kmeans_plus_plus(v)  # (E, R, K, D)
        R = centers.shape[1]
        tolerance = self.tol * v.var(dim=1, unbiased=False).mean(-1)  # (E,)
        n_iter = torch.zeros(E, R, dtype=torch.int64, device=v.device)
        done = torch.zeros(E, R, dtype=torch.bool, device=v.device)
        work = _ActiveSet(v)
        for _ in range(self.max_iter):  # each problem stops at its own convergence
            (rows,), i = work.data, work.index
            current, finished = centers[i], done[i]
            labels = _center_scores(rows, current.flatten(1, 2)).view(-1, N, R, K).argmin(-1)
            new = self._centers(rows, labels, current)
            shift = (new - current).square().sum((-1, -2))  # (A, R)
            centers[i] = torch.where(finished[..., None, None], current, new)
            n_iter[i] += (~finished).long()
            done[i] = finished | (shift <= tolerance[i, None])
            if not work.update(~done.all(-1)):
                break
        distances = _squared_distances(v, centers.flatten(1, 2)).view(E, N, R, K)
        inertia = distances.min(-1).values.sum(1)  # (E, R)
        best = inertia.argmin(-1)
        pick = torch.arange(E, device=v.device)
        self.centers.copy_(centers[pick, best])
        self.inertia.copy_(inertia[pick, best])
        self.n_iter.copy_(n_iter[pick, best])
        return self

    def _kmeans_plus_plus(self, v: torch.Tensor) -> torch.Tensor:
        E, N, _ = v.shape
        R, K = self.n_init, self.num_components
        generator = torch.Generator(device=v.device)
        generator.manual_seed(self.seed if self.seed is not None else int(torch.randint(2**62, ())))
        pick = torch.arange(E, device=v.device)[:, None]
        first = torch.randint(N, (E, R), generator=generator, device=v.device)
        chosen = [v[pick, first]]  # (E, R, D) each
        norms = _squared_norms(v)
        closest = _squared_distances(v, chosen[0], norms).mT  # (E, R, N)
        for _ in range(1, K):
            weights = closest.reshape(E * R, N)
            # All-zero weights (fewer distinct points than K) fall back to uniform draws.
            weights = torch.where(
                weights.sum(-1, keepdim=True) > 0, weights, torch.ones_like(weights)
            )
            index = torch.multinomial(weights, 1, generator=generator).view(E, R)
            chosen.append(v[pick, index])
            closest = torch.minimum(closest, _squared_distances(v, chosen[-1], norms).mT)
        return torch.stack(chosen, dim=2)  # (E, R, K, D)

    @staticmethod
    def _centers(v: torch.Tensor, labels: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        E, N, R, K, D = *labels.shape, previous.shape[2], v.shape[-1]
        one_hot = nn.functional.one_hot(labels, K).to(v.dtype).view(E, N, R * K)
        sums = (one_hot.mT @ v).view(E, R, K, D)
        counts = one_hot.sum(1).view(E, R, K, 1)
        return torch.where(counts > 0, sums / counts.clamp(min=1), previous)

    def predict(self, v: torch.Tensor) -> torch.Tensor:
        """Index of the nearest centre, int64 of v's leading shape."""
        rows, shape = _per_instance("v", v, self.instances, self.in_features, self.centers)
        return _center_scores(rows, self.centers).argmin(-1).reshape(shape)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        """One-hot gate m (..., K) for v (..., D)."""
        return nn.functional.one_hot(self.predict(v), self.num_components).to(self.centers.dtype)

    def extra_repr(self) -> str:
        return (
            f"num_components={self.num_components}, in_features={self.in_features}, "
            f"instances={self.instances}"
        )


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
        self.num_components = _checks.positive_int("num_components", num_components)
        self.in_features = _checks.positive_int("in_features", in_features)
        self.covariance = _checks.choice("covariance", covariance, COVARIANCES)
        self.instances = _checks.positive_int("instances", instances)
        self.reg_covar = _checks.finite_number("reg_covar", reg_covar, minimum=0.0)
        self.max_iter = _checks.positive_int("max_iter", max_iter)
        self.tol = _checks.finite_number("tol", tol, minimum=0.0)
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
            return _squared_norms(v)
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
        self.weights.copy_(_checks.tensor("weights", weights, ndim=(1, 2), last=K, like=like))
        self.means.copy_(_checks.tensor("means", means, ndim=(2, 3), last=D, like=like))
        cov = _checks.tensor("covariances", covariances, ndim=(1, 2, 3, 4), like=like)
        if self.covariance == "full":
            self.precisions_cholesky.copy_(self._precision_cholesky_full(cov.expand(E, K, D, D)))
        else:
            self.precisions_cholesky.copy_(cov.rsqrt().expand_as(self.precisions_cholesky))

    @torch.no_grad()
    def fit(
        self, v: torch.Tensor, init: dict[str, torch.Tensor] | None = None
    ) -> GaussianMixtureGate:
        """EM on v (N, D) or (E, N, D). ``init``: ``dict(weights=, means=, covariances=)``
        to start from instead of k-means. Returns ``self``."""
        v = _problems("v", v, self.instances, self.in_features, self.means)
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
        work = _ActiveSet(v) if v_squared is None else _ActiveSet(v, v_squared)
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
        return self

    def log_likelihood(self, v: torch.Tensor) -> torch.Tensor:
        """Mean log-likelihood per instance, (E,): scikit-learn's ``score``."""
        rows, _ = _per_instance("v", v, self.instances, self.in_features, self.means)
        return torch.logsumexp(self._weighted_log_prob(rows, self._parameters_now), -1).mean(-1)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        """Responsibilities m (..., K) for v (..., D); rows sum to one."""
        rows, shape = _per_instance("v", v, self.instances, self.in_features, self.means)
        log_prob = self._weighted_log_prob(rows, self._parameters_now)
        return torch.softmax(log_prob, -1).reshape(*shape, self.num_components)

    def extra_repr(self) -> str:
        return (
            f"num_components={self.num_components}, in_features={self.in_features}, "
            f"covariance={self.covariance!r}, instances={self.instances}"
        )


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

    needs_gate_input = True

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
        self.gate = gate
        self.num_components = gate.num_components
        self.instances = gate.instances
        self.in_features = _checks.positive_int("in_features", in_features)
        self.out_features = _checks.positive_int("out_features", out_features)
        self.weighting = _checks.choice("weighting", weighting, ("squared", "linear"))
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
        rows, shape = _per_instance("z", z, E, F, self.experts.weight)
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
                raise ValueError("give the gate features v (or the gate output m)")
            m = self.gate(v)
        return (m.unsqueeze(-1) * self.expert_outputs(z)).sum(-2)

    @torch.no_grad()
    def fit(
        self,
        z: torch.Tensor,
        y: torch.Tensor,
        *,
        v: torch.Tensor,
        ridge: float | None = None,
        sample_weight: torch.Tensor | None = None,
        fit_gate: bool = True,
    ) -> MixtureOfReadouts:
        """Fit the gate on v (unless ``fit_gate=False``), then the K readouts; ``self``."""
        z = _checks.tensor("z", z, ndim=(2, 3), last=self.in_features)
        y = _checks.tensor("y", y, ndim=(2, 3), last=self.out_features)
        if v.shape[:-1] != z.shape[:-1]:
            raise ValueError(
                f"v must have the leading shape of z {tuple(z.shape[:-1])}, got {tuple(v.shape)}"
            )
        if self.instances > 1 and z.ndim != 3:
            raise ValueError(f"z must be (B, T, F) with B = instances = {self.instances}")
        if sample_weight is not None:
            sample_weight = _checks.tensor("sample_weight", sample_weight, ndim=z.ndim - 1)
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


def _stack(per_component: list[RidgeStatistics]) -> RidgeStatistics:
    """K statistics of (E, ·) problems → one of (E, K, ·) problems."""
    first = per_component[0]
    return RidgeStatistics(
        *(
            torch.stack([getattr(s, name) for s in per_component], 1)
            for name in ("gram", "cross", "target_power", "count")
        ),
        first.bias,
    )


def _unflatten(stats: RidgeStatistics, E: int, K: int) -> RidgeStatistics:
    return RidgeStatistics(
        *(
            getattr(stats, name).unflatten(0, (E, K))
            for name in ("gram", "cross", "target_power", "count")
        ),
        stats.bias,
    )


def delay_embed(series: torch.Tensor, dim: int = 13, stride: int = 1) -> torch.Tensor:
    r"""Delay embedding :math:`v(t) = [s(t), s(t-\tau), \dots, s(t-(d-1)\tau)]`.

    ``series`` (..., T, F) → (..., T, dim·F), newest first; steps before the start of the
    series are zero. ch. 7.2.2 gates Mackey-Glass on a 13-dimensional embedding.
    """
    _checks.positive_int("dim", dim)
    _checks.positive_int("stride", stride)
    series = _checks.tensor("series", series, ndim=(2, 3, 4))
    T = series.shape[-2]
    parts = []
    for lag in range(0, dim * stride, stride):
        shifted = torch.zeros_like(series)
        if lag < T:
            shifted[..., lag:, :] = series[..., : T - lag, :]
        parts.append(shifted)
    return torch.cat(parts, dim=-1)
