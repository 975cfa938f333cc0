r"""Classification of whole sequences from a reservoir's states: variable lengths in one
padded batch, many reservoir instances at once, a closed-form or a logistic readout.

For sequence b of length :math:`T_b` with echo states x(1..T_b) the features are

* ``pooling="last"``: :math:`z_b = x(T_b)`;
* ``pooling="mean"``: :math:`z_b = \frac1{T_b}\sum_{t \le T_b} x(t)`;
* ``pooling="mean+last"``: both, side by side, :math:`z_b = [\bar x_b, x(T_b)]` (2N
  features: the mean keeps the whole sequence, the last state its end);
* ``pooling="points"``: the states at D equally spaced points of the sequence,
  :math:`z_b = [x(\tau_1), \dots, x(\tau_D)]`,
  :math:`\tau_d = 1 + (T_b - 1)\frac{d - 1}{D - 1}`, x linearly interpolated between
  steps (D·N features: a fixed-size view of a sequence of any length that keeps its
  course);
* ``pooling="votes"``: every step votes: a readout is fitted on each step's
  :math:`x(t)` with the sequence's label, and the class scores are summed over the steps,
  :math:`s_b = \sum_{t \le T_b} W x(t) + c`.

The readout is ridge regression onto one-hot targets (``readout="ridge"``: closed form, from
the same sufficient statistics as :class:`~torch_esn.Readout`) or multinomial logistic
regression (``readout="logistic"``: :math:`\sum_b -\log p_{y_b}(z_b) + \lambda\|W\|^2`,
L-BFGS in float64), whose ``predict_proba`` are probabilities.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

from . import checks
from .linalg import dual_ridge
from .readout import Readout
from .reservoir import Reservoir
from .statistics import RidgeStatistics

POOLINGS = ("last", "mean", "mean+last", "points", "votes")
# a batch's sequences are run in this many groups of similar length (Japanese Vowels: 31 %
# fewer steps than one padded run, and more groups save little more)
LENGTH_GROUPS = 4
READOUTS = ("ridge", "logistic")


class SequenceClassifier(nn.Module):
    """Sequence classes from a :class:`~torch_esn.Reservoir`'s states.

    Shapes: inputs ``u`` (B, T, M) padded after each sequence's end, ``lengths`` (B,) int64
    in [1, T] (all T when omitted), labels (B,) int64 in [0, C). With a reservoir of E
    instances, B = k·E and sequence b is read by instance b // k (its own readout): E
    classifiers fitted at once.

    Args:
        reservoir: the reservoir (no output feedback).
        num_classes: C.
        pooling: ``"last"``, ``"mean"``, ``"mean+last"``, ``"points"`` or ``"votes"``
            (module docstring).
        points: D ≥ 2, the points of ``pooling="points"`` (unused by the others).
        readout: ``"ridge"`` or ``"logistic"``.
        ridge: λ ≥ 0 (ridge: on the standardised features when ``standardize``).
        standardize: scale the ridge penalty by each feature's variance (ridge readout).
        max_iterations: L-BFGS iterations of the logistic readout.
    """

    def __init__(
        self,
        reservoir: Reservoir,
        num_classes: int,
        *,
        pooling: str = "last",
        readout: str = "ridge",
        ridge: float = 1e-6,
        standardize: bool = False,
        max_iterations: int = 200,
        points: int = 5,
    ) -> None:
        super().__init__()
        if not isinstance(reservoir, Reservoir) or reservoir.feedback_size:
            raise ValueError("reservoir must be a torch_esn.Reservoir without output feedback")
        self.reservoir = reservoir
        self.num_classes = checks.positive_int("num_classes", num_classes)
        if self.num_classes < 2:
            raise ValueError(f"num_classes must be at least 2, got {num_classes}")
        self.pooling = checks.choice("pooling", pooling, POOLINGS)
        self.readout_kind = checks.choice("readout", readout, READOUTS)
        self.ridge = checks.finite_number("ridge", ridge, minimum=0.0)
        self.standardize = bool(standardize)
        self.max_iterations = checks.positive_int("max_iterations", max_iterations)
        self.points = int(points)
        if self.pooling == "points" and (checks.positive_int("points", points) < 2):
            raise ValueError(f"points must be at least 2, got {points}")
        self.readout = Readout(
            reservoir.hidden_size * {"mean+last": 2, "points": self.points}.get(self.pooling, 1),
            self.num_classes,
            instances=reservoir.instances,
            dtype=torch.float64,
            device=reservoir.device,
        )

    # ------------------------------------------------------------------ features
    def _inputs(self, u: torch.Tensor, lengths: torch.Tensor | None):
        u = checks.tensor("u", u, ndim=3, last=self.reservoir.input_size)
        B, T = u.shape[:2]
        if B == 0:
            raise ValueError("u must hold at least one sequence, got a batch of 0")
        checks.batch_for_instances("u", B, self.reservoir.instances)
        if lengths is None:
            lengths = torch.full((B,), T, dtype=torch.int64, device=u.device)
        elif (
            not isinstance(lengths, torch.Tensor)
            or lengths.dtype != torch.int64
            or lengths.shape != (B,)
        ):
            raise ValueError(f"lengths must be an int64 tensor of shape ({B},)")
        elif bool((lengths < 1).any()) or bool((lengths > T).any()):
            raise ValueError(f"lengths must lie in [1, {T}], got {checks.short(lengths)}")
        return u, lengths.to(u.device)

    @torch.no_grad()
    def features(self, u: torch.Tensor, lengths: torch.Tensor | None = None):
        """``(z, weight)``: pooled features (B, 1, N) ((B, 1, 2N) for ``"mean+last"``,
        (B, 1, D·N) for ``"points"``) with weight (B, 1) of ones, or for votes every step's
        state (B, T, N) with weight 1 on the valid steps, 0 after.

        For ``"last"``, ``"mean"`` and ``"mean+last"`` on the CPU the fused kernel runs
        every sequence only to its own end and keeps only the sums and last states
        (:meth:`~torch_esn.operator.StepOperator.pooled`). Otherwise the pooled features
        are harvested in :data:`LENGTH_GROUPS` groups: each instance's sequences sorted by
        length, each group run only to its longest (padding costs steps; the features are
        those of one padded run)."""
        u, lengths = self._inputs(u, lengths)
        u = u.to(self.reservoir.dtype)
        if self.pooling == "votes":
            x = self.reservoir(u)[0].double()
            valid = torch.arange(x.shape[1], device=x.device) < lengths[:, None]
            return x, valid.double()
        if self.pooling in ("last", "mean", "mean+last"):
            pooled = self.reservoir.operator(live=False).pooled(u, None, lengths)
            if pooled is not None:
                z = self._from_sum_and_last(*pooled, lengths)
                return z.unsqueeze(1), torch.ones(len(z), 1, dtype=torch.float64, device=z.device)
        z = None
        for rows in self._length_groups(lengths):
            steps = int(lengths[rows].max())
            x = self.reservoir(u[rows, :steps])[0].double()
            pooled = self._pool(x, lengths[rows])
            if z is None:
                z = pooled.new_empty(len(u), pooled.shape[-1])
            z[rows] = pooled
        return z.unsqueeze(1), torch.ones(len(z), 1, dtype=torch.float64, device=z.device)

    def _length_groups(self, lengths: torch.Tensor) -> list[torch.Tensor]:
        """Row indices of the groups: each instance's k sequences sorted by length (longest
        first) and cut into equal shares, every group holding its share of each instance
        (rows of instance e before those of e + 1, as the reservoir reads a batch)."""
        E = self.reservoir.instances
        k = len(lengths) // E
        order = lengths.view(E, k).argsort(dim=1, descending=True, stable=True)
        rows = order + k * torch.arange(E, device=lengths.device)[:, None]  # (E, k)
        groups = min(LENGTH_GROUPS, k)
        bounds = [k * g // groups for g in range(groups + 1)]
        return [rows[:, lo:hi].reshape(-1) for lo, hi in itertools.pairwise(bounds)]

    def _from_sum_and_last(self, total, last, lengths) -> torch.Tensor:
        """The pooled features (B, ·) in float64 from the states' sums and last states."""
        if self.pooling == "last":
            return last.double()
        N = total.shape[-1]
        z = total.new_empty(
            len(total), 2 * N if self.pooling == "mean+last" else N, dtype=torch.float64
        )
        torch.div(total, lengths[:, None], out=z[:, :N])
        if self.pooling == "mean+last":
            z[:, N:] = last
        return z

    def _pool(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """The pooled features (B, ·) of states x (B, T, N) of sequences of ``lengths``."""
        if self.pooling == "points":
            return self._at_points(x, lengths)
        last = x[torch.arange(len(x), device=x.device), lengths - 1]
        if self.pooling == "last":
            return last
        valid = (torch.arange(x.shape[1], device=x.device) < lengths[:, None]).double()
        mean = (x * valid.unsqueeze(-1)).sum(1) / lengths[:, None].double()
        return mean if self.pooling == "mean" else torch.cat([mean, last], -1)

    def _at_points(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """x (B, T, N) interpolated at the D points τ_d of each sequence: (B, D·N)."""
        fraction = torch.linspace(0, 1, self.points, dtype=x.dtype, device=x.device)
        where = (lengths[:, None] - 1).to(x.dtype) * fraction  # (B, D), 0-based positions
        below = where.floor().long()
        above = torch.minimum(below + 1, lengths[:, None] - 1)
        share = (where - below).unsqueeze(-1)
        rows = torch.arange(len(x), device=x.device)[:, None]
        z = (1 - share) * x[rows, below] + share * x[rows, above]  # (B, D, N)
        return z.reshape(len(x), -1)

    def _per_instance(self, t: torch.Tensor) -> torch.Tensor:
        """(B, T, ·) → (E, k·T, ·): each instance's rows together."""
        E = self.reservoir.instances
        return t.reshape(E, -1, *t.shape[2:])

    # ------------------------------------------------------------------ fitting
    @torch.no_grad()
    def _fit_ridge(self, z, w, targets) -> None:
        zs, ys = self._per_instance(z), self._per_instance(targets)
        if self.pooling != "votes" and self.ridge > 0 and zs.shape[1] <= zs.shape[2]:
            # fewer sequences than features: the (R, R) system of the same minimiser
            if not bool(torch.isfinite(zs.sum())):  # a NaN or inf anywhere makes the sum one
                raise ValueError("the pooled features hold NaN or inf: check the inputs")
            penalty = (
                None  # from the features' variances
                if self.standardize
                else torch.ones(zs.shape[-1], dtype=zs.dtype, device=zs.device)
            )
            coefficients = dual_ridge(zs, ys, self.ridge, penalty)
            if coefficients is not None:
                self.readout.set_coefficients(coefficients)
                return
        stats = RidgeStatistics.from_data(
            zs, ys, self._per_instance(w), instances=self.reservoir.instances
        )
        self.readout.fit_statistics(stats, ridge=self.ridge, standardize=self.standardize)

    def _fit_logistic(self, z, w, labels) -> None:
        E, C = self.reservoir.instances, self.num_classes
        zs, ws = self._per_instance(z), self._per_instance(w)  # (E, R, N), (E, R)
        ys = self._per_instance(labels.unsqueeze(1).expand(w.shape))  # (E, R)
        weight = zs.new_zeros(E, zs.shape[-1], C).requires_grad_()
        bias = zs.new_zeros(E, 1, C).requires_grad_()
        optimiser = torch.optim.LBFGS(
            [weight, bias],
            max_iter=self.max_iterations,
            line_search_fn="strong_wolfe",
            tolerance_grad=1e-10,
            tolerance_change=1e-14,
        )

        def loss():
            optimiser.zero_grad()
            logits = torch.baddbmm(bias, zs, weight)  # (E, R, C)
            nll = nn.functional.cross_entropy(
                logits.reshape(-1, C), ys.reshape(-1), reduction="none"
            )
            value = (nll * ws.reshape(-1)).sum() + self.ridge * (weight * weight).sum()
            value.backward()
            return value

        optimiser.step(loss)
        with torch.no_grad():
            self.readout.weight.copy_(weight.mT)
            self.readout.bias.copy_(bias[:, 0])

    def fit(self, u: torch.Tensor, labels: torch.Tensor, lengths=None) -> SequenceClassifier:
        """Fit every instance's readout on its sequences; returns ``self``."""
        z, w = self.features(u, lengths)
        if (
            not isinstance(labels, torch.Tensor)
            or labels.dtype != torch.int64
            or labels.shape != (len(z),)
        ):
            raise ValueError(f"labels must be an int64 tensor of shape ({len(z)},)")
        labels = labels.to(z.device)
        if bool((labels < 0).any()) or bool((labels >= self.num_classes).any()):
            raise ValueError(f"labels must lie in [0, {self.num_classes})")
        if self.readout_kind == "logistic":
            self._fit_logistic(z, w, labels)
        else:
            one_hot = nn.functional.one_hot(labels, self.num_classes).double()
            self._fit_ridge(z, w, one_hot.unsqueeze(1).expand(*w.shape, -1))
        return self

    # ------------------------------------------------------------------ predicting
    @torch.no_grad()
    def decision_function(self, u: torch.Tensor, lengths=None) -> torch.Tensor:
        """Class scores (B, C): the readout of the pooled features (votes: summed over the
        valid steps)."""
        z, w = self.features(u, lengths)
        scores = self.readout(self._per_instance(z)).reshape(*w.shape, -1)  # (B, T', C)
        return (scores * w.unsqueeze(-1)).sum(1)

    def predict(self, u: torch.Tensor, lengths=None) -> torch.Tensor:
        """The class of the largest score, (B,) int64."""
        return self.decision_function(u, lengths).argmax(-1)

    @torch.no_grad()
    def predict_proba(self, u: torch.Tensor, lengths=None) -> torch.Tensor:
        """Class probabilities (B, C) of the logistic readout (votes: of the summed
        scores)."""
        if self.readout_kind != "logistic":
            raise ValueError(
                "predict_proba needs readout='logistic' (ridge scores are no probabilities)"
            )
        return self.decision_function(u, lengths).softmax(-1)
