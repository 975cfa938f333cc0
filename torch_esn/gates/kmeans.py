"""K-means gate: one-hot weights of the nearest centre (thesis ch. 7.1.4)."""

from __future__ import annotations

import math

import torch
from torch import nn

from .. import checks
from ._common import (
    ActiveSet,
    center_scores,
    mark_non_finite,
    mean_feature_variance,
    problems,
    squared_distances,
    squared_norms,
)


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
        self.num_components = checks.positive_int("num_components", num_components)
        self.in_features = checks.positive_int("in_features", in_features)
        self.instances = checks.positive_int("instances", instances)
        self.n_init = checks.positive_int("n_init", n_init)
        self.max_iter = checks.positive_int("max_iter", max_iter)
        self.tol = checks.finite_number("tol", tol, minimum=0.0)
        self.seed = seed
        new = dict(device=device, dtype=dtype or torch.get_default_dtype())
        self.register_buffer("centers", torch.zeros(instances, num_components, in_features, **new))
        self.register_buffer("inertia", torch.full((instances,), math.inf, **new))
        self.register_buffer("n_iter", torch.zeros(instances, dtype=torch.int64, device=device))
        self.register_buffer("fitted", torch.tensor(False, device=device))

    @torch.no_grad()
    def fit(self, v: torch.Tensor, init: torch.Tensor | None = None) -> KMeansGate:
        """Fit on v (N, D) or (E, N, D); ``init`` (K, D) or (E, K, D) replaces k-means++
        (with one restart). Returns ``self``."""
        v = problems("v", v, self.instances, self.in_features, self.centers)
        E, N, D = v.shape
        K = self.num_components
        if N < K:
            raise ValueError(f"v has {N} rows per instance, fewer than num_components={K}")
        norms = squared_norms(v)
        if init is not None:
            init = checks.tensor("init", init, ndim=(2, 3), last=D, like=self.centers)
            if init.shape[-2] != K or (init.ndim == 3 and init.shape[0] not in (1, E)):
                raise ValueError(
                    f"init must be (K, D) or (E, K, D) = ({K}, {D}) or ({E}, {K}, {D}), got "
                    f"{tuple(init.shape)}"
                )
            centers = init.expand(E, K, D).reshape(E, 1, K, D).clone()
        else:
            centers = self._kmeans_plus_plus(v, norms)  # (E, R, K, D)
        R = centers.shape[1]
        tolerance = self.tol * mean_feature_variance(v, norms).to(v.dtype)  # (E,)
        n_iter = torch.zeros(E, R, dtype=torch.int64, device=v.device)
        done = torch.zeros(E, R, dtype=torch.bool, device=v.device)
        sums = CenterSums(E, R, K, D, v.device)
        labels_before = torch.full((E, N, R), -1, dtype=torch.int64, device=v.device)
        work = ActiveSet(v)
        for _ in range(self.max_iter):  # each problem stops at its own convergence
            (rows,), i = work.data, work.index
            current, finished = centers[i], done[i]
            labels = center_scores(rows, current.flatten(1, 2)).view(-1, N, R, K).argmin(-1)
            sums.move(rows, i, labels_before[i], labels)
            labels_before[i] = labels
            new = sums.centers(i, current)
            shift = (new - current).square().sum((-1, -2))  # (A, R)
            centers[i] = torch.where(finished[..., None, None], current, new)
            n_iter[i] += (~finished).long()
            done[i] = finished | (shift <= tolerance[i, None])
            if not work.update(~done.all(-1)):
                break
        distances = squared_distances(v, centers.flatten(1, 2), norms).view(E, N, R, K)
        inertia = distances.min(-1).values.sum(1)  # (E, R)
        best = inertia.argmin(-1)
        pick = torch.arange(E, device=v.device)
        self.centers.copy_(centers[pick, best])
        self.inertia.copy_(inertia[pick, best])
        self.n_iter.copy_(n_iter[pick, best])
        self.fitted.fill_(True)
        return self

    def _kmeans_plus_plus(self, v: torch.Tensor, norms: torch.Tensor) -> torch.Tensor:
        E, N, _ = v.shape
        R, K = self.n_init, self.num_components
        generator = torch.Generator(device=v.device)
        generator.manual_seed(self.seed if self.seed is not None else int(torch.randint(2**62, ())))
        pick = torch.arange(E, device=v.device)[:, None]
        first = torch.randint(N, (E, R), generator=generator, device=v.device)
        chosen = [v[pick, first]]  # (E, R, D) each
        closest = squared_distances(v, chosen[0], norms).mT  # (E, R, N)
        for _ in range(1, K):
            weights = closest.reshape(E * R, N)
            # All-zero weights (fewer distinct points than K) fall back to uniform draws.
            weights = torch.where(
                weights.sum(-1, keepdim=True) > 0, weights, torch.ones_like(weights)
            )
            index = torch.multinomial(weights, 1, generator=generator).view(E, R)
            chosen.append(v[pick, index])
            closest = torch.minimum(closest, squared_distances(v, chosen[-1], norms).mT)
        return torch.stack(chosen, dim=2)  # (E, R, K, D)

    def predict(self, v: torch.Tensor) -> torch.Tensor:
        """Index of the nearest centre, int64 of v's leading shape; −1 for rows whose
        features are not all finite."""
        rows, shape = self._rows(v)
        labels = center_scores(rows, self.centers).argmin(-1)
        if not checks.all_finite(rows):
            labels = labels.masked_fill(~torch.isfinite(rows).all(-1), -1)
        return labels.reshape(shape)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        """One-hot gate m (..., K) for v (..., D) (NaN rows for non-finite features)."""
        rows, shape = self._rows(v)
        labels = center_scores(rows, self.centers).argmin(-1)
        m = nn.functional.one_hot(labels, self.num_components).to(self.centers.dtype)
        return mark_non_finite(rows, m).reshape(*shape, self.num_components)

    def _rows(self, v):
        checks.fitted(self, "this KMeansGate")
        return checks.instance_rows("v", v, self.instances, self.in_features, self.centers)

    def extra_repr(self) -> str:
        return (
            f"num_components={self.num_components}, in_features={self.in_features}, "
            f"instances={self.instances}"
        )


class CenterSums:
    """Each centre's sum of rows and count, kept across Lloyd iterations: an iteration adds
    and subtracts only the rows whose label changed, which after the first few iterations
    are a small fraction of them. The sums are float64 and the rows are added to them one by
    one in order, so they do not drift, and an instance's sums do not depend on the other
    instances fitted beside it.

    Slot (e, r, k) holds restart r's centre k of instance e.
    """

    CHUNK = 1 << 14  # changed rows converted to float64 at a time

    def __init__(self, E: int, R: int, K: int, D: int, device) -> None:
        self.R, self.K = R, K
        self.sums = torch.zeros(E * R * K, D, dtype=torch.float64, device=device)
        self.counts = torch.zeros(E * R * K, dtype=torch.int64, device=device)

    def move(self, v, index, before, after) -> None:
        """Rows v (A, N, D) of instances ``index`` (A,) change labels (A, N, R) from
        ``before`` (−1: in no centre yet) to ``after``."""
        a, n, r = (after != before).nonzero(as_tuple=True)
        base = (index[a] * self.R + r) * self.K
        old, new = before[a, n, r], after[a, n, r]
        had = old >= 0
        self.counts.index_add_(0, base + new, torch.ones_like(base))
        self.counts.index_add_(0, (base + old)[had], torch.full_like(base[had], -1))
        for lo in range(0, len(a), self.CHUNK):
            part = slice(lo, lo + self.CHUNK)
            rows = v[a[part], n[part]].double()
            self.sums.index_add_(0, base[part] + new[part], rows)
            keep = had[part]
            self.sums.index_add_(0, (base[part] + old[part])[keep], rows[keep], alpha=-1)

    def centers(self, index, previous) -> torch.Tensor:
        """The mean of each centre's rows for instances ``index``, (A, R, K, D) in
        ``previous``'s dtype; a centre without rows keeps ``previous``."""
        A, R, K, D = previous.shape
        slots = (index[:, None] * (R * K) + torch.arange(R * K, device=index.device)).flatten()
        sums = self.sums[slots].view(A, R, K, D)
        counts = self.counts[slots].view(A, R, K, 1)
        means = (sums / counts.clamp(min=1)).to(previous.dtype)
        return torch.where(counts > 0, means, previous)
