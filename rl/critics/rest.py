"""Episode starts at the reservoir's rest state, tabulated over a one-dimensional observation.

A reservoir started from the zero state at an episode's first observation x₀ sees its input
jump from 0 to x₀ and reads it as motion; for a system that starts at rest (Mountain Car's
ẋ₀ = 0) the rest state under x₀ (:meth:`torch_esn.Reservoir.rest_state`) is the echo state of
a history in which nothing moved. :class:`RestStateTable` computes every trial's rest state
once on a grid of first observations and interpolates it at each reset.
"""

from __future__ import annotations

import torch

from torch_esn import Reservoir


def check_rest_grid(grid, observation_size: int) -> tuple[float, float, int]:
    if observation_size != 1:
        raise ValueError(f"rest_grid needs a one-dimensional observation, got {observation_size}")
    try:
        low, high, points = float(grid[0]), float(grid[1]), int(grid[2])
        valid = len(grid) == 3 and low < high and points >= 2
    except (TypeError, ValueError, IndexError):
        valid = False
    if not valid:
        raise ValueError(
            f"rest_grid must be (low, high, points) with low < high and points ≥ 2, got {grid!r}"
        )
    return low, high, points


class RestStateTable:
    """Rest states of B reservoir instances at ``points`` evenly spaced observations in
    [low, high], each under the same held action input, interpolated linearly.

    Args:
        grid: (low, high, points).
        action: (A,) the held action's input columns (e.g. force 0).
        iterations: refinement steps of each fixed-point solve.
    """

    def __init__(
        self,
        grid: tuple[float, float, int],
        action: torch.Tensor,
        iterations: int,
        tolerance: float | None = None,
    ):
        self.grid, self.action = grid, action
        self.iterations, self.tolerance = iterations, tolerance
        self._key: tuple | None = None
        self._base = self._segments = None

    def __call__(self, reservoir: Reservoir, obs: torch.Tensor):
        """Every instance's rest state under ``obs`` (B, 1), (B, N); and which observations
        lie outside the grid (B,) (their rows are clamped to its edge: solve them exactly)."""
        low, high, points = self.grid
        base, segments = self._table(reservoir)
        position = obs[:, 0].sub(low).mul_((points - 1) / (high - low))
        clamped = position.clamp(0, points - 1)
        left = clamped.floor().clamp_(max=points - 2)
        start_and_slope = segments.index_select(0, left.long().add_(base))  # (B, 2, N)
        offset = (clamped - left).unsqueeze(-1)
        rest = torch.addcmul(start_and_slope[:, 0], start_and_slope[:, 1], offset)
        return rest, clamped != position

    def _table(self, reservoir: Reservoir):
        """``(base, segments)``: the table as segments, (B·(points − 1), 2, N), whose row
        base[b] + g holds instance b's rest state at grid point g and the step to point
        g + 1; base (B,) = b·(points − 1). Rebuilt when the reservoir changes."""
        solve = (self.iterations, self.tolerance)
        key = (solve, *((t.data_ptr(), t._version) for t in reservoir.buffers()))
        if self._key != key:
            low, high, points = self.grid
            B, N = reservoir.instances, reservoir.hidden_size
            grid = torch.linspace(low, high, points, dtype=reservoir.dtype, device=reservoir.device)
            action = self.action.to(grid).expand(points, -1)
            u = torch.cat([grid.unsqueeze(-1), action], -1).repeat(B, 1)
            with torch.no_grad():  # rows instance-major: row b·points + g is instance b
                table = reservoir.rest_state(
                    u, iterations=self.iterations, tolerance=self.tolerance
                )
            table = table.view(B, points, N)
            self._segments = torch.stack([table[:, :-1], table.diff(dim=1)], 2).view(-1, 2, N)
            self._base = torch.arange(B, device=grid.device) * (points - 1)
            self._key = key
        return self._base, self._segments


class RestStateCache:
    """The last rest state solved for each trial and the first observation it was solved
    under. A reset at the same observation copies it instead of solving again: every episode
    of a system started at one fixed state (Acrobot's dead hang) needs one solve per trial,
    not one per episode (for Acrobot's N = 400, 30 iterations of an N² product each).

    A cached state is bit for bit the fresh solve: the solve is per instance
    (:meth:`torch_esn.Reservoir.rest_state` with ``instances``), so its result does not
    depend on which trials reset beside it. Forgotten when the reservoir's tensors or the
    solve's settings change; never used for a reservoir with trainable weights (its rest
    state must carry their gradient).
    """

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._obs = self._rest = None

    def lookup(self, reservoir: Reservoir, obs: torch.Tensor, solve):
        """``(rest, hit)``: the cached states (B, N) and which of them hold for ``obs``
        (B, M), (B,); ``solve`` names the solve's settings (its iterations, tolerance)."""
        tensors = (*reservoir.buffers(), *reservoir.parameters())
        key = (solve, obs.shape, *((t.data_ptr(), t._version) for t in tensors))
        if self._key != key or any(t.requires_grad for t in tensors):
            B, N = obs.shape[0], reservoir.hidden_size
            self._obs = torch.full_like(obs, float("nan"))  # NaN equals nothing: no hits
            self._rest = obs.new_zeros(B, N)
            self._key = key
        return self._rest, (self._obs == obs).all(-1)

    def store(self, trials: torch.Tensor, obs: torch.Tensor, rest: torch.Tensor) -> None:
        """Remember the states ``rest`` (k, N) solved for ``trials`` (k,) under ``obs`` (k, M)."""
        self._obs[trials] = obs
        self._rest[trials] = rest
