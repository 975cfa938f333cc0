r"""Tile coding (CMAC) and a linear critic over it: Sutton (1996)'s full-state learner.

A tiling partitions some of the observation's dimensions into a grid of tiles; a tile
coder holds several groups of tilings, each group over its own dimensions, every tiling
of a group displaced from the others. An observation activates one tile per tiling, so
its features are n = (number of tilings) indices into the coder's tiles, and

.. math:: Q(s, a) = \sum_{i=1}^{n} w_{a,\,\mathrm{tile}_i(s)}

Tiling k of a group with K tilings over dimensions d₁, d₂, … is displaced by
(k/K)·(2j + 1) tile widths along its j-th dimension (modulo one tile): the asymmetric
displacements Sutton & Barto (2018, §9.5.4) recommend over uniform ones. A periodic
dimension (an angle) wraps around its range; the others get one extra tile at the top, so
the displaced grids still cover the range and no tile stands for two places.

Shapes: observations (B, M); tile indices (B, n); weights (B, C, T) for B trials, C
actions, T tiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import combinations

import torch
from torch import nn

from ._common import check_observation


class TileCoder:
    """Groups of displaced tilings over a box of observations.

    Args:
        low, high: the box, (M,) each; observations outside it land in the edge tiles.
        groups: ``(dims, intervals, tilings)`` per group: the dimensions it tiles, the
            tiles along each of them, the number of displaced tilings.
        periodic: per dimension, whether it wraps around its range (angles).
    """

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        groups: Sequence[tuple[Sequence[int], Sequence[int], int]],
        periodic: Sequence[bool] | None = None,
    ) -> None:
        self.low = torch.tensor([float(v) for v in low], dtype=torch.float64)
        self.high = torch.tensor([float(v) for v in high], dtype=torch.float64)
        M = len(self.low)
        if self.high.shape != (M,) or not bool((self.high > self.low).all()):
            raise ValueError(f"need high > low in every dimension, got {low} and {high}")
        self.periodic = tuple(bool(p) for p in (periodic or [False] * M))
        if len(self.periodic) != M:
            raise ValueError(f"periodic must have {M} entries, got {len(self.periodic)}")
        if not groups:
            raise ValueError("groups must name at least one group of tilings")
        self.groups = []
        start = 0
        for dims, intervals, tilings in groups:
            dims, intervals = tuple(int(d) for d in dims), tuple(int(i) for i in intervals)
            if not dims or len(dims) != len(intervals) or any(not 0 <= d < M for d in dims):
                raise ValueError(
                    f"a group needs dimensions in 0..{M - 1} and one interval count each, "
                    f"got dims {dims}, intervals {intervals}"
                )
            if tilings < 1 or min(intervals) < 1:
                raise ValueError(
                    f"tilings and intervals must be positive, got {tilings}, {intervals}"
                )
            bins = tuple(
                n if self.periodic[d] else n + 1 for d, n in zip(dims, intervals, strict=True)
            )
            size = math.prod(bins)
            self.groups.append((dims, intervals, bins, tilings, start, size))
            start += tilings * size
        self.num_tiles = start
        self.num_tilings = sum(g[3] for g in self.groups)
        self._table = self._tiling_table()
        self._tables: dict = {}

    def _tiling_table(self) -> dict[str, torch.Tensor]:
        """Every tiling as one row, its group's dimensions padded to the widest group's:
        dims (n, D) the dimensions it reads, intervals and shift (n, D) in tile widths
        (0 for a pad), bins and strides (n, D) of its tiles' mixed-radix index (1 and 0 for
        a pad), periodic (n, D), base (n,) its first tile. One call then codes all tilings
        at once, in the arithmetic of a group at a time."""
        D = max(len(g[0]) for g in self.groups)
        rows = {k: [] for k in ("dims", "intervals", "shift", "bins", "strides", "periodic")}
        base = []
        for dims, intervals, bins, tilings, start, size in self.groups:
            d = len(dims)
            k = torch.arange(tilings, dtype=torch.float64)
            odd = 2 * torch.arange(d, dtype=torch.float64) + 1
            shift = torch.remainder(k[:, None] * odd / tilings, 1.0)  # (K, d) in tile widths
            strides = [math.prod(bins[j + 1 :]) for j in range(d)]
            pad = D - d
            for t in range(tilings):
                rows["dims"].append(list(dims) + [0] * pad)
                rows["intervals"].append([float(n) for n in intervals] + [0.0] * pad)
                rows["shift"].append(shift[t].tolist() + [0.0] * pad)
                rows["bins"].append(list(bins) + [1] * pad)
                rows["strides"].append(strides + [0] * pad)
                rows["periodic"].append([self.periodic[j] for j in dims] + [False] * pad)
                base.append(start + t * size)
        table = {
            k: torch.tensor(v, dtype=torch.float64 if k in ("intervals", "shift") else None)
            for k, v in rows.items()
        }
        table["base"] = torch.tensor(base)
        return table

    def _table_like(self, obs: torch.Tensor) -> dict[str, torch.Tensor]:
        key = (obs.device, obs.dtype)
        if key not in self._tables:
            self._tables[key] = {
                k: v.to(obs.device, obs.dtype if v.is_floating_point() else None)
                for k, v in self._table.items()
            } | {
                "low": self.low.to(obs),
                "span": (self.high - self.low).to(obs),
            }
        return self._tables[key]

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        """The active tile of every tiling, (B, M) → (B, n) int64 in [0, num_tiles)."""
        t = self._table_like(obs)
        unit = (obs - t["low"]) / t["span"]  # (B, M), the box as [0, 1)
        u = unit[:, t["dims"]]  # (B, n, D)
        periodic = t["periodic"]
        u = torch.where(periodic, torch.remainder(u, 1.0), u.clamp(0.0, 1.0))
        coord = torch.floor(u * t["intervals"] + t["shift"]).long()
        bins = t["bins"]
        coord = torch.where(periodic, torch.remainder(coord, bins), coord.clamp(max=bins - 1))
        return t["base"] + (coord * t["strides"]).sum(-1)

    @classmethod
    def sutton_acrobot(cls) -> TileCoder:
        """Sutton (1996)'s coder for the acrobot's (θ₁, θ₂, θ̇₁, θ̇₂): 6 intervals per angle,
        7 per velocity (±4π, ±9π); 12 tilings over all four, 3 over each triple, 2 over
        each pair and 3 over each single dimension: 48 tilings."""
        intervals = (6, 6, 7, 7)
        groups = [((0, 1, 2, 3), intervals, 12)]
        for size, tilings in ((3, 3), (2, 2), (1, 3)):
            for dims in combinations(range(4), size):
                groups.append((dims, tuple(intervals[d] for d in dims), tilings))
        return cls(
            low=(-math.pi, -math.pi, -4 * math.pi, -9 * math.pi),
            high=(math.pi, math.pi, 4 * math.pi, 9 * math.pi),
            groups=groups,
            periodic=(True, True, False, False),
        )


class TileCodingCritic(nn.Module):
    """A linear critic over a :class:`TileCoder`, one weight table per trial (CMAC).

    ``rate`` is the step on Q(s, a): each of the n active weights moves by rate / n
    (Sutton 1996: α = 0.2 with 48 tilings). Q₀ = ``initial_value`` (0: optimistic where
    every step costs −1, so a greedy learner explores by itself).

    Args:
        num_trials: B. coder: the tile coder. num_actions: C.
    """

    def __init__(
        self,
        num_trials: int,
        coder: TileCoder,
        *,
        num_actions: int = 3,
        initial_value: float = 0.0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if isinstance(num_actions, bool) or not isinstance(num_actions, int) or num_actions < 2:
            raise ValueError(f"num_actions must be an integer ≥ 2, got {num_actions!r}")
        self.coder, self.num_actions = coder, num_actions
        self.observation_size = len(coder.low)
        per_weight = initial_value / coder.num_tilings
        shape = (num_trials, num_actions, coder.num_tiles)
        self.register_buffer("weight", torch.full(shape, per_weight, dtype=dtype))
        self.parameter_rates = 1.0 / coder.num_tilings

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q of each action, (B, C), for observations (B, M)."""
        obs = check_observation(obs, len(self.weight), self.observation_size, self.weight)
        self._tiles = self.coder(obs)  # (B, n)
        B, C = len(obs), self.num_actions
        index = self._tiles.unsqueeze(1).expand(B, C, -1)
        return self.weight.gather(2, index).sum(-1)

    def commit(self, action: torch.Tensor) -> torch.Tensor:
        """The flat indices of (s, a)'s active weights, (B, n) int64."""
        return action.unsqueeze(-1) * self.coder.num_tiles + self._tiles

    def reset(self, mask: torch.Tensor | None = None, obs: torch.Tensor | None = None) -> None:
        """Stateless between episodes."""

    def q_gradient(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Q(s, a) for the active weights ``memory`` (B, n), and its gradient over the
        P = C·T weights: one at the active ones (B, P)."""
        flat = self.weight.view(len(memory), -1)
        q = flat.gather(1, memory).sum(-1)
        return q, torch.zeros_like(flat).scatter_(1, memory, 1.0)

    def q_gradient_sparse(self, memory: torch.Tensor):
        """:meth:`q_gradient` as its nonzero entries: Q (B,), indices and values (B, n)."""
        flat = self.parameters_view()
        return flat.gather(1, memory).sum(-1), memory, torch.ones_like(memory, dtype=flat.dtype)

    def parameters_view(self) -> torch.Tensor:
        """The weights as (B, P), a view the trainers may step in place."""
        return self.weight.view(len(self.weight), -1)

    @torch.no_grad()
    def add_to_parameters(self, step: torch.Tensor) -> None:
        """w ← w + step for a (B, P) step over the weights."""
        self.weight.view(len(step), -1).add_(step)

    @torch.no_grad()
    def update(self, memory, target, rate: float, mask=None) -> torch.Tensor:
        """Q(s, a) ← Q(s, a) + rate (target − Q(s, a)), spread over the active weights, on
        the masked trials; returns the TD errors."""
        flat = self.weight.view(len(memory), -1)
        error = target - flat.gather(1, memory).sum(-1)
        step = rate * self.parameter_rates * error
        if mask is not None:
            step = torch.where(mask, step, 0.0)
        flat.scatter_add_(1, memory, step.unsqueeze(-1).expand_as(memory).to(flat.dtype))
        return error
