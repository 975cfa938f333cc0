r"""Feature maps: what a readout sees, z(t), and what a mixture's gate sees, v(t).

* :class:`EmbellishedState` — the readout's features :math:`z = [u, x, u^2, x^2, \hat y(t-1)]`
  (thesis ch. 5.1.3), parts by flag.
* Gate inputs (thesis ch. 7.1–7.2) — :class:`EchoStateGate` (v = x, the default),
  :class:`DelayEmbedding` (v = [u(t), u(t−τ), …], ch. 7.2.2) and :class:`GateFunction`
  (any function of u and x). Each gives v for a teacher-forced sequence and, step by step
  with a small memory, in closed loop, so fitting and generation see the same features.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from . import checks


class EmbellishedState(nn.Module):
    r"""Concatenate the parts of the embellished state, in this order:

    .. math::  z(t) = [\,u(t),\; x(t),\; u(t)^{\circ 2},\; x(t)^{\circ 2},\; \hat y(t-1)\,]

    where each part is present when its flag is set (``x`` always is). The thesis's
    value-function ESNs use ``EmbellishedState(squares=True)``, i.e. ``[u, x, u², x²]``: 2(M + N)
    features (its parameter counts, 206 for M = 3 and N = 100, include the inputs' squares
    although ch. 5.1.3 writes {u, x, x²}).

    Shapes: ``u`` (..., M), ``x`` (..., N), ``y_prev`` (..., O) → ``z`` (..., F) with
    ``F = num_features(M, N, O)``; any leading dimensions, e.g. (B, T) or (B,).

    Args:
        input: include u(t) (the readout's "direct input" connections).
        squares: include the element-wise squares of the included u and x.
        previous_output: include ŷ(t−1), the previous prediction or teacher value (ch. 7).
    """

    def __init__(self, input: bool = True, squares: bool = False, previous_output: bool = False):
        super().__init__()
        self.input = bool(input)
        self.squares = bool(squares)
        self.previous_output = bool(previous_output)

    def num_features(self, input_size: int, hidden_size: int, output_size: int = 0) -> int:
        """F, the size of z for inputs of size M, states of size N and outputs of size O."""
        base = hidden_size + (input_size if self.input else 0)
        return base * (2 if self.squares else 1) + (output_size if self.previous_output else 0)

    def state_columns(self, input_size: int, hidden_size: int) -> slice:
        """Where x sits in z."""
        start = input_size if self.input else 0
        return slice(start, start + hidden_size)

    def columns(self, input_size: int, hidden_size: int, output_size: int = 0) -> dict:
        """Where each part sits in z: ``{"u", "x", "u2", "x2", "y_prev"}`` → slice, for the
        parts present, in :meth:`forward`'s order (to write z's parts in place)."""
        sizes = {"u": input_size if self.input else 0, "x": hidden_size}
        if self.squares:
            sizes.update(u2=sizes["u"], x2=hidden_size)
        if self.previous_output:
            sizes["y_prev"] = output_size
        columns, start = {}, 0
        for part, size in sizes.items():
            if size or part == "x":
                columns[part] = slice(start, start + size)
            start += size
        return columns

    def forward(
        self, u: torch.Tensor, x: torch.Tensor, y_prev: torch.Tensor | None = None
    ) -> torch.Tensor:
        if self.squares:  # [u, x, u², x²] in one concatenation
            parts = [u, x, u * u, x * x] if self.input else [x, x * x]
        else:
            parts = [u, x] if self.input else [x]
        if self.previous_output:
            if y_prev is None:
                raise ValueError(
                    "y_prev is required: these features include the previous output ŷ(t−1)"
                )
            parts.append(y_prev)
        return torch.cat(parts, dim=-1)

    def extra_repr(self) -> str:
        return f"input={self.input}, squares={self.squares}, previous_output={self.previous_output}"


def delay_embed(series: torch.Tensor, dim: int = 13, stride: int = 1) -> torch.Tensor:
    r"""Delay embedding :math:`v(t) = [s(t), s(t-\tau), \dots, s(t-(d-1)\tau)]`, τ = ``stride``.

    ``series`` (..., T, F) → (..., T, dim·F), newest first; steps before the start of the
    series are zero. Ch. 7.2.2 gates Mackey-Glass on a 13-dimensional embedding.
    """
    checks.positive_int("dim", dim)
    checks.positive_int("stride", stride)
    series = checks.tensor("series", series, ndim=(2, 3, 4))
    T = series.shape[-2]
    parts = []
    for lag in range(0, dim * stride, stride):
        shifted = torch.zeros_like(series)
        if lag < T:
            shifted[..., lag:, :] = series[..., : T - lag, :]
        parts.append(shifted)
    return torch.cat(parts, dim=-1)


class EchoStateGate(nn.Module):
    """Gate on the echo state itself: v(t) = x(t) (thesis ch. 7.1, the default)."""

    def num_features(self, input_size: int, hidden_size: int) -> int:
        return hidden_size

    def sequence(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """v for a teacher-forced run: u (B, T, M), x (B, T, N) → (B, T, N)."""
        return x

    def start(self, history: torch.Tensor | None, batch: int) -> None:
        return None

    def step(self, u: torch.Tensor, x: torch.Tensor, memory: None):
        """v(t) for one closed-loop step, and the memory for the next."""
        return x, memory


class DelayEmbedding(nn.Module):
    r"""Gate on a delay embedding of the inputs,
    :math:`v(t) = [u(t), u(t-\tau), \dots, u(t-(d-1)\tau)]` (ch. 7.2.2 uses d = 13 on
    Mackey-Glass); inputs before the start of the history are zero, as in :func:`delay_embed`.

    In closed loop the memory holds the (d − 1)·τ inputs before the current one, newest first,
    (B, (d − 1)τ, M).

    Args:
        dim: d, the number of delayed copies. stride: τ, the lag between copies, in steps.
    """

    def __init__(self, dim: int = 13, stride: int = 1) -> None:
        super().__init__()
        self.dim = checks.positive_int("dim", dim)
        self.stride = checks.positive_int("stride", stride)

    @property
    def span(self) -> int:
        """(d − 1)·τ, the inputs remembered before the current one."""
        return (self.dim - 1) * self.stride

    def num_features(self, input_size: int, hidden_size: int) -> int:
        return self.dim * input_size

    def sequence(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return delay_embed(u, self.dim, self.stride)

    def start(self, history: torch.Tensor | None, batch: int) -> torch.Tensor | None:
        """Memory before the first closed-loop input, from the inputs that preceded it,
        ``history`` (B, T', M) oldest first (None: none, zeros)."""
        if self.span == 0:
            return None
        if history is None:
            return None  # filled with zeros at the first step, when M is known
        recent = history.flip(1)[:, : self.span]
        if recent.shape[1] < self.span:
            pad = recent.new_zeros(recent.shape[0], self.span - recent.shape[1], recent.shape[2])
            recent = torch.cat([recent, pad], 1)
        return recent

    def step(self, u: torch.Tensor, x: torch.Tensor, memory: torch.Tensor | None):
        if self.span == 0:
            return u, None
        if memory is None:
            memory = u.new_zeros(u.shape[0], self.span, u.shape[-1])
        window = torch.cat([u.unsqueeze(1), memory], 1)  # (B, span + 1, M), newest first
        v = window[:, :: self.stride].flatten(1)
        return v, window[:, : self.span]

    def extra_repr(self) -> str:
        return f"dim={self.dim}, stride={self.stride}"


class GateFunction(nn.Module):
    """Gate on any function of the current input and echo state, v(t) = f(u(t), x(t)).

    ``f`` maps u (..., M) and x (..., N) to v (..., D) for any leading dimensions (it is
    called on whole teacher-forced sequences and on single closed-loop steps alike).
    """

    def __init__(self, function: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], size: int):
        super().__init__()
        if not callable(function):
            raise TypeError(f"function must be callable, got {type(function).__name__}")
        self.function, self.size = function, checks.positive_int("size", size)

    def num_features(self, input_size: int, hidden_size: int) -> int:
        return self.size

    def sequence(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self._call(u, x)

    def start(self, history: torch.Tensor | None, batch: int) -> None:
        return None

    def step(self, u: torch.Tensor, x: torch.Tensor, memory: None):
        return self._call(u, x), None

    def _call(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        v = self.function(u, x)
        if not isinstance(v, torch.Tensor) or v.shape != (*x.shape[:-1], self.size):
            got = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
            raise ValueError(
                f"the gate function must return shape {(*x.shape[:-1], self.size)}, got {got}"
            )
        return v
