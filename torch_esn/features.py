"""The embellished state z(t) that the readout sees (thesis ch. 5.1.3, SPEC §1)."""

from __future__ import annotations

import torch
from torch import nn


class EmbellishedState(nn.Module):
    r"""Concatenate the parts of the embellished state, in this order:

    .. math::  z(t) = [\,u(t),\; x(t),\; u(t)^{\circ 2},\; x(t)^{\circ 2},\; \hat y(t-1)\,]

    where each part is present when its flag is set (``x`` always is). The thesis's RL
    critics use ``EmbellishedState(squares=True)``, i.e. ``[u, x, u², x²]``: 2(M + N)
    features, 206 for Mountain Car (SPEC §1, Decision).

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
