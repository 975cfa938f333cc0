"""Trial-outcome prediction from the fixed-point records of training (thesis ch. 4.6)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from .attractors import NONE, FixedPointRecords


def natural_break(scores: torch.Tensor) -> float:
    """The threshold splitting 1-D scores into two groups with the least within-group
    variance (two-class Jenks / Otsu: exact over all splits of the sorted scores). Ch. 4.6
    divides successful from unsuccessful trials at such a break (1500 goals there)."""
    x = torch.as_tensor(scores, dtype=torch.float64).flatten().sort().values
    if len(x) < 2 or float(x[0]) == float(x[-1]):
        raise ValueError("scores must hold at least two distinct values")
    n = len(x)
    k = torch.arange(1, n, dtype=torch.float64)  # left group sizes
    left_sum, left_sq = x.cumsum(0)[:-1], (x * x).cumsum(0)[:-1]
    right_sum, right_sq = x.sum() - left_sum, (x * x).sum() - left_sq
    within = left_sq - left_sum**2 / k + right_sq - right_sum**2 / (n - k)
    within[x[1:] == x[:-1]] = float("inf")  # a split must fall between distinct values
    i = int(within.argmin())
    return float((x[i] + x[i + 1]) / 2)


def embed(kind: torch.Tensor, records: int, cells: torch.Tensor | None = None) -> torch.Tensor:
    """Fixed-point structure embedded in time (ch. 4.6): per trial, the class of every cell
    (one-hot over stable, unstable, semi-stable) in each of the first ``records`` records,
    concatenated. ``cells`` keeps only those cells (default: the cells that ever hold a fixed
    point in any trial, the thesis's reduced space). (R, B, G − 1) → (B, records·|cells|·3)."""
    if not 1 <= records <= len(kind):
        raise ValueError(f"records must be in [1, {len(kind)}], got {records}")
    if cells is None:
        cells = torch.nonzero((kind != NONE).any(0).any(0)).flatten()
    window = kind[:records][:, :, cells].long()  # (L, B, K)
    onehot = torch.nn.functional.one_hot(window, 4)[..., 1:].double()  # drop "none"
    return onehot.permute(1, 0, 2, 3).reshape(kind.shape[1], -1)


@dataclass
class OutcomePrediction:
    """Per embedding length: K-means (k = 2) true-positive rates of each class (ch. 4.6,
    Fig. 4.11) and a cross-validated logistic regression's balanced accuracy."""

    steps: list[int]
    kmeans_success: list[float]
    kmeans_failure: list[float]
    logistic_balanced: list[float]

    def earliest(self, accuracy: float = 0.9) -> int | None:
        """The first embedding length (steps) at which the classifier's balanced accuracy
        reaches ``accuracy``."""
        for step, value in zip(self.steps, self.logistic_balanced, strict=True):
            if value >= accuracy:
                return step
        return None


def predict_outcomes(
    records: FixedPointRecords,
    success: torch.Tensor,
    lengths: Sequence[int],
    *,
    folds: int = 5,
    seed: int = 0,
) -> OutcomePrediction:
    """Can a trial's success be told from its early attractor? For each embedding length L
    (records), cluster the embeddings (:func:`embed`) with K-means, k = 2, name the two
    clusters one to one by the classes (the naming with the higher mean rate), and give
    each class's true-positive rate
    (the thesis's measure); and fit a logistic regression (scikit-learn), scored by
    stratified ``folds``-fold cross-validated balanced accuracy.

    Args:
        records: fixed-point records of B trials. success: (B,) bool outcome per trial.
        lengths: embedding lengths in records (the record at step 0 is the first).
    """
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_score

    success = torch.as_tensor(success, dtype=torch.bool)
    if success.shape != (records.kind.shape[1],):
        raise ValueError(
            f"success must have shape ({records.kind.shape[1]},), got {tuple(success.shape)}"
        )
    y = success.numpy()
    if y.all() or not y.any():
        raise ValueError("success must hold both successful and unsuccessful trials")
    steps, tp_success, tp_failure, balanced = [], [], [], []
    cells = torch.nonzero((records.kind != NONE).any(0).any(0)).flatten()
    for length in lengths:
        x = embed(records.kind, length, cells).numpy()
        with warnings.catch_warnings():  # early embeddings may all be equal: one cluster
            warnings.simplefilter("ignore", ConvergenceWarning)
            labels = KMeans(2, n_init=10, random_state=seed).fit_predict(x).astype(bool)
        # name the clusters one to one, the way that gives the higher mean of the two rates
        rates = [((c == y)[y].mean(), (c == y)[~y].mean()) for c in (labels, ~labels)]
        rate_success, rate_failure = max(rates, key=sum)
        tp_success.append(float(rate_success))
        tp_failure.append(float(rate_failure))
        splits = StratifiedKFold(folds, shuffle=True, random_state=seed)
        model = LogisticRegression(max_iter=2000, C=1.0)
        balanced.append(
            float(cross_val_score(model, x, y, cv=splits, scoring="balanced_accuracy").mean())
        )
        steps.append(int(records.steps[length - 1]))
    return OutcomePrediction(steps, tp_success, tp_failure, balanced)


@dataclass
class OutcomeComponents:
    """Principal components of the time-embedded fixed-point records (ch. 4.6, Fig. 4.12),
    each reshaped to (records, cells, 3): the weight of every (record, cell, class).

    Attributes:
        unsuccessful, successful: the first component of each class's trials alone.
        overall: (C, records, cells, 3) the first C components of all trials.
        explained: (C,) the share of variance each overall component explains.
        steps: (records,) training steps; positions: (cells,) the cells' midpoints.
    """

    unsuccessful: torch.Tensor
    successful: torch.Tensor
    overall: torch.Tensor
    explained: torch.Tensor
    steps: torch.Tensor
    positions: torch.Tensor


def outcome_components(
    records: FixedPointRecords, success: torch.Tensor, length: int, components: int = 4
) -> OutcomeComponents:
    """PCA (scikit-learn) of :func:`embed` over the first ``length`` records, as the thesis
    does it: on the unsuccessful trials, on the successful ones, and on all. The sign of a
    component is arbitrary; each is returned with its largest weight positive."""
    from sklearn.decomposition import PCA

    success = torch.as_tensor(success, dtype=torch.bool)
    if success.shape != (records.kind.shape[1],):
        raise ValueError(
            f"success must have shape ({records.kind.shape[1]},), got {tuple(success.shape)}"
        )
    cells = torch.nonzero((records.kind != NONE).any(0).any(0)).flatten()
    x = embed(records.kind.cpu(), length, cells.cpu()).numpy()
    y = success.cpu().numpy()
    for name, rows in (("unsuccessful", ~y), ("successful", y)):
        if rows.sum() < 2:
            raise ValueError(f"need at least two {name} trials, got {int(rows.sum())}")

    def fitted(data, count):
        pca = PCA(count).fit(data)
        weights = torch.from_numpy(pca.components_)
        largest = weights.gather(1, weights.abs().argmax(1, keepdim=True))
        return weights * largest.sign(), torch.from_numpy(pca.explained_variance_ratio_)

    shape = (length, len(cells), 3)
    overall, explained = fitted(x, min(components, *x.shape))
    return OutcomeComponents(
        unsuccessful=fitted(x[~y], 1)[0][0].view(shape),
        successful=fitted(x[y], 1)[0][0].view(shape),
        overall=overall.view(-1, *shape),
        explained=explained,
        steps=records.steps[:length].clone(),
        positions=((records.grid[:-1] + records.grid[1:]) / 2)[cells],
    )
