r"""Nonlinear vector autoregression (NVAR), the "next generation" reservoir computer
(Gauthier, Bollt, Griffith & Barbosa 2021): no random reservoir, only time-delayed copies
of the input and their polynomial monomials, read out linearly.

.. math::

    O_{lin}(t) = [x(t), x(t-s), \dots, x(t-(k-1)s)] \in \mathbb R^{kd}, \qquad
    O(t) = [O_{lin}(t),\ \text{unique monomials of } O_{lin}(t) \text{ of degree } 2..p]

with a constant term from the readout's bias. :class:`NVAR` is the feature map (for
sequences, and step by step with a memory of the recent inputs, as a closed loop needs);
:class:`NGRC` fits the readout with the ridge machinery of :class:`~torch_esn.Readout` and
forecasts closed loop, optionally as an integrator: x(t+1) = x(t) + W O(t).

Shapes: series (B, T, d); features (B, T, D) with D = :meth:`NVAR.num_features`.
"""

from __future__ import annotations

from itertools import combinations_with_replacement

import torch
from torch import nn

from . import checks
from .readout import Readout


class NVAR(nn.Module):
    """The NVAR feature map: k delayed copies (stride s) and their monomials to degree p.

    Inputs before the start of a sequence count as zero (as :func:`~torch_esn.delay_embed`);
    drop the first (k − 1)·s steps of a fit as warm-up.

    Args:
        input_size: d. delays: k. stride: s (steps between delayed copies).
        degree: p, the highest monomial degree (1: a linear VAR).
    """

    def __init__(self, input_size: int, delays: int = 2, stride: int = 1, degree: int = 2):
        super().__init__()
        self.input_size = checks.positive_int("input_size", input_size)
        self.delays = checks.positive_int("delays", delays)
        self.stride = checks.positive_int("stride", stride)
        self.degree = checks.positive_int("degree", degree)
        linear = self.delays * self.input_size
        terms = [
            c
            for q in range(2, self.degree + 1)
            for c in combinations_with_replacement(range(linear), q)
        ]
        self.monomials = terms  # index tuples into O_lin, in lexicographic order per degree
        self._index = [
            torch.tensor([c[i] for c in terms if len(c) == q], dtype=torch.int64)
            for q in range(2, self.degree + 1)
            for i in range(q)
        ]

    @property
    def span(self) -> int:
        """(k − 1)·s, the inputs remembered before the current one (the warm-up)."""
        return (self.delays - 1) * self.stride

    def num_features(self) -> int:
        """D = kd + the number of unique monomials of degree 2..p."""
        return self.delays * self.input_size + len(self.monomials)

    def _nonlinear(self, linear: torch.Tensor) -> torch.Tensor:
        parts, i = [linear], 0
        for q in range(2, self.degree + 1):
            product = linear.index_select(-1, self._index[i].to(linear.device))
            for j in range(1, q):
                product = product * linear.index_select(-1, self._index[i + j].to(linear.device))
            parts.append(product)
            i += q
        return torch.cat(parts, -1)

    def forward(self, series: torch.Tensor) -> torch.Tensor:
        """Features (B, T, D) of a sequence (B, T, d)."""
        series = checks.tensor("series", series, ndim=3, last=self.input_size)
        T = series.shape[1]
        copies = []
        for lag in range(0, self.delays * self.stride, self.stride):
            shifted = torch.zeros_like(series)
            if lag < T:
                shifted[:, lag:] = series[:, : T - lag]
            copies.append(shifted)
        return self._nonlinear(torch.cat(copies, -1))

    def start(self, history: torch.Tensor) -> torch.Tensor:
        """The memory before the next input: the last (k − 1)·s inputs of ``history``
        (B, T', d), newest first (zeros before its start), (B, span, d)."""
        recent = history.flip(1)[:, : self.span]
        if recent.shape[1] < self.span:
            pad = recent.new_zeros(recent.shape[0], self.span - recent.shape[1], recent.shape[2])
            recent = torch.cat([recent, pad], 1)
        return recent

    def step(self, x: torch.Tensor, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, D) of the current input x (B, d) and the memory for the next step."""
        window = torch.cat([x.unsqueeze(1), memory], 1)  # (B, span + 1, d), newest first
        linear = window[:, :: self.stride].flatten(1)
        return self._nonlinear(linear), window[:, : self.span]

    def extra_repr(self) -> str:
        return (
            f"input_size={self.input_size}, delays={self.delays}, stride={self.stride}, "
            f"degree={self.degree}, features={self.num_features()}"
        )


class NGRC(nn.Module):
    """An NVAR feature map with a ridge readout, fitted one step ahead and run closed loop.

    With ``difference=True`` the readout predicts the increment, x(t+1) = x(t) + W O(t)
    (Gauthier et al.'s form for flows sampled finely); otherwise x(t+1) = W O(t).

    Args:
        nvar: the feature map. ridge: λ. regularize_bias: penalise the constant term too
            (Gauthier et al. regularise every coefficient).
    """

    def __init__(
        self,
        nvar: NVAR,
        *,
        ridge: float = 0.0,
        difference: bool = True,
        regularize_bias: bool = True,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.nvar, self.difference = nvar, bool(difference)
        d = nvar.input_size
        self.readout = Readout(
            nvar.num_features(), d, ridge=ridge, regularize_bias=regularize_bias, dtype=dtype
        )

    @torch.no_grad()
    def fit(self, series: torch.Tensor, *, warmup: int | None = None) -> NGRC:
        """Fit one step ahead on ``series`` (B, T, d): features of s(t), target s(t+1) (or
        the increment), leaving out the first ``warmup`` steps (default (k − 1)·s)."""
        series = checks.tensor(
            "series", series, ndim=3, last=self.nvar.input_size, like=self.readout.weight
        )
        warmup = self.nvar.span if warmup is None else checks.non_negative_int("warmup", warmup)
        if series.shape[1] - 1 <= warmup:
            raise ValueError(f"series needs more than warmup + 1 = {warmup + 1} steps")
        features = self.nvar(series[:, :-1])
        target = series[:, 1:] - series[:, :-1] if self.difference else series[:, 1:]
        self.readout.fit(features[:, warmup:], target[:, warmup:])
        return self

    def warm_up(self, series: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The closed loop's start after ``series`` (B, T, d): its last value and the
        memory of the values before it."""
        return series[:, -1], self.nvar.start(series[:, :-1])

    @torch.no_grad()
    def run(self, start: tuple[torch.Tensor, torch.Tensor], steps: int) -> torch.Tensor:
        """``steps`` closed-loop predictions (B, steps, d) from :meth:`warm_up`'s start."""
        checks.positive_int("steps", steps)
        if not isinstance(start, tuple | list) or len(start) != 2:
            raise ValueError("start must be warm_up's (x, memory) pair")
        d, span = self.nvar.input_size, self.nvar.span
        x = checks.tensor("start's x", start[0], ndim=2, last=d, like=self.readout.weight)
        memory = checks.tensor("start's memory", start[1], ndim=3, last=d, like=self.readout.weight)
        if memory.shape[:2] != (x.shape[0], span):
            raise ValueError(
                f"start's memory must have shape ({x.shape[0]}, {span}, {d}) (the last "
                f"{span} inputs), got {tuple(memory.shape)}"
            )
        outputs = []
        for _ in range(steps):
            features, memory = self.nvar.step(x, memory)
            y = self.readout(features)
            x = x + y if self.difference else y
            outputs.append(x)
        return torch.stack(outputs, 1)
