"""TableCritic: a lookup table over a two-dimensional state and the actions (Algorithm 1)."""

from __future__ import annotations

import torch
from torch import nn

from ._common import check_observation, check_states


class TableCritic(nn.Module):
    """Lookup table over (x, ẋ, a) with one table per trial, Q₀ = 0 (optimistic: every
    step costs −1).

    The thesis's grid (ch. 4): x ∈ [−1.2, 0.5] in steps of 0.1 (18 points) and
    ẋ ∈ [−2.7, 2.7] in steps of 0.1 (55 points), 2970 entries with 3 actions; a state is
    looked up at its nearest grid point (values outside the grid clamp to its edge).
    Observations are the full state (x, ẋ), (B, 2).

    Args:
        num_trials: B. num_actions: C.
        x_range, v_range, step: the grid. initial_value: Q₀.
    """

    def __init__(
        self,
        num_trials: int,
        *,
        num_actions: int = 3,
        x_range: tuple[float, float] = (-1.2, 0.5),
        v_range: tuple[float, float] = (-2.7, 2.7),
        step: float = 0.1,
        initial_value: float = 0.0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if isinstance(num_actions, bool) or not isinstance(num_actions, int) or num_actions < 2:
            raise ValueError(f"num_actions must be an integer ≥ 2, got {num_actions!r}")
        self.num_actions = num_actions
        self.x_low, self.v_low, self.step = x_range[0], v_range[0], step
        self.x_bins = round((x_range[1] - x_range[0]) / step) + 1
        self.v_bins = round((v_range[1] - v_range[0]) / step) + 1
        self.initial_value = initial_value
        shape = (num_trials, self.x_bins, self.v_bins, num_actions)
        self.register_buffer("table", torch.full(shape, initial_value, dtype=dtype))

    def cells(self, obs: torch.Tensor) -> torch.Tensor:
        """Flat (x, ẋ) cell index per trial, (B,) int64."""
        i = torch.round((obs[:, 0] - self.x_low) / self.step).long().clamp(0, self.x_bins - 1)
        j = torch.round((obs[:, 1] - self.v_low) / self.step).long().clamp(0, self.v_bins - 1)
        return i * self.v_bins + j

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q of each action, (B, C), for full states (B, 2)."""
        obs = check_observation(obs, len(self.table), 2, self.table)
        rows = torch.arange(len(obs), device=obs.device)
        self._cells = self.cells(obs)
        return self.table.view(len(obs), -1, self.num_actions)[rows, self._cells]

    def q_at(self, states: torch.Tensor) -> torch.Tensor:
        """Q of each action at G states per trial, (B, G, 2) → (B, G, C), without touching
        the critic's pending choice (for analysis: fixed points, policy maps)."""
        states = check_states(states, len(self.table), 2)
        i = torch.round((states[..., 0] - self.x_low) / self.step).long().clamp(0, self.x_bins - 1)
        j = torch.round((states[..., 1] - self.v_low) / self.step).long().clamp(0, self.v_bins - 1)
        flat = self.table.view(len(self.table), -1, self.num_actions)
        return torch.gather(
            flat, 1, (i * self.v_bins + j).unsqueeze(-1).expand(-1, -1, self.num_actions)
        )

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """The flat table index of (s, a) per trial, (B,) int64."""
        return self._cells * self.num_actions + action

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """Stateless between episodes."""

    parameter_rates = 1.0  # every parameter steps at the trainer's rate

    def q_gradient(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Q(s, a) of the entries ``memory`` (B,) and its gradient with respect to the
        table, one-hot (B, P) over the P = cells · C entries (for eligibility traces)."""
        flat = self.table.view(len(memory), -1)
        q = flat.gather(1, memory.unsqueeze(1))[:, 0]
        gradient = torch.zeros_like(flat).scatter_(1, memory.unsqueeze(1), 1.0)
        return q, gradient

    def q_gradient_sparse(self, memory: torch.Tensor):
        """:meth:`q_gradient` as its nonzero entries: Q (B,), indices and values (B, 1)."""
        flat = self.parameters_view()
        index = memory.unsqueeze(1)
        return flat.gather(1, index)[:, 0], index, torch.ones_like(index, dtype=flat.dtype)

    def parameters_view(self) -> torch.Tensor:
        """The table as (B, P), a view the trainers may step in place."""
        return self.table.view(len(self.table), -1)

    @torch.no_grad()
    def add_to_parameters(self, step: torch.Tensor) -> None:
        """Q ← Q + step for a (B, P) step over the table's entries."""
        self.table.view(len(step), -1).add_(step)

    @torch.no_grad()
    def update(self, memory, target, rate: float, mask=None) -> torch.Tensor:
        """Q(s, a) ← Q(s, a) + rate (target − Q(s, a)) on the masked trials, for the
        entries ``memory`` returned by :meth:`commit`; returns the TD errors."""
        B = len(memory)
        flat = self.table.view(B, -1)
        rows = torch.arange(B, device=memory.device)
        error = target - flat[rows, memory]
        step = rate * error if mask is None else torch.where(mask, rate * error, 0.0)
        flat[rows, memory] += step
        return error
