"""Optimal references: value iteration for the two Mountain Cars, a heuristic for Acrobot.

Every learning result is reported as a fraction of the optimum of the *same* dynamics: the
thesis's simulator differs from ours in unstated ways (its lookup table reports more goals
per 1000 steps than this simulator's optimum allows), so its absolute numbers cannot be
compared directly.

Value iteration runs on a regular grid over (x, ẋ) (and, for the Modified Mountain Car,
the count of consecutive steps already spent in the goal region), with the minimum-time
Bellman equation

.. math:: V(s) = \\min_a \\; 1 + [s' \\text{ not terminal}]\\, V(s'), \\qquad s' = f(s, a)

and V between grid points by bilinear interpolation. The true dynamics ``f`` are those of
the environment object itself (its ``_advance``), so every configuration has its own
optimum. :func:`greedy_rollout` then runs the greedy policy on the continuous dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .envs import Acrobot, ModifiedMountainCar, MountainCar
from .envs.base import ACTION_VALUES


@dataclass
class ValueFunction:
    """Steps-to-goal V on a grid; ``values`` has shape (C, P, Q) for C counter levels,
    P positions and Q velocities."""

    env: MountainCar | ModifiedMountainCar
    positions: torch.Tensor
    velocities: torch.Tensor
    values: torch.Tensor
    iterations: int
    periodic: bool

    def interpolate(self, state: torch.Tensor, counter: torch.Tensor) -> torch.Tensor:
        """V at continuous states (B, 2) with counters (B,) int64, (B,)."""
        return _bilinear(self, state, counter)

    def q_values(self, state: torch.Tensor, counter: torch.Tensor | None = None) -> torch.Tensor:
        """Steps to goal after each action, (B, 3): 1 + V(f(s, a)), 1 on a terminal s'."""
        counter = torch.zeros(len(state), dtype=torch.int64) if counter is None else counter
        out = []
        for force in ACTION_VALUES:
            nxt = self.env.advance(state, torch.full_like(state[:, 0], force))
            done, next_counter = _terminal(self.env, nxt, counter)
            value = self.interpolate(nxt, next_counter.clamp(max=self.values.shape[0] - 1))
            out.append(1.0 + torch.where(done, 0.0, value))
        return torch.stack(out, -1)

    def policy(self, state: torch.Tensor, counter: torch.Tensor | None = None) -> torch.Tensor:
        """Greedy action indices (B,)."""
        return self.q_values(state, counter).argmin(-1)


def _terminal(env, nxt, counter):
    """Whether s' ends the episode, and the goal counter after the step."""
    if isinstance(env, ModifiedMountainCar):
        inside = env.at_goal(nxt)
        counter = torch.where(inside, counter + 1, 0)
        return counter >= env.goal_steps, counter
    return env.at_goal(nxt), counter


def _stencil(vf: ValueFunction, state, counter):
    """Bilinear interpolation of V at (B,) states: flat indices (B, 4) and weights (B, 4)."""
    x, v = state[:, 0], state[:, 1]
    P, Q = len(vf.positions), len(vf.velocities)
    x0, dx = float(vf.positions[0]), float(vf.positions[1] - vf.positions[0])
    v0, dv = float(vf.velocities[0]), float(vf.velocities[1] - vf.velocities[0])
    fx = (x - x0) / dx
    if vf.periodic:
        i = torch.floor(fx)
        wx = fx - i
        i0 = torch.remainder(i.long(), P)
        i1 = torch.remainder(i0 + 1, P)
    else:
        fx = fx.clamp(0, P - 1)
        i0 = fx.floor().long().clamp(max=P - 2)
        wx, i1 = fx - i0, i0 + 1
    fv = ((v - v0) / dv).clamp(0, Q - 1)
    j0 = fv.floor().long().clamp(max=Q - 2)
    wv, j1 = fv - j0, j0 + 1
    base = counter * (P * Q)
    index = torch.stack(
        [base + i0 * Q + j0, base + i1 * Q + j0, base + i0 * Q + j1, base + i1 * Q + j1], -1
    )
    weight = torch.stack([(1 - wx) * (1 - wv), wx * (1 - wv), (1 - wx) * wv, wx * wv], -1)
    return index, weight


def _bilinear(vf: ValueFunction, state, counter):
    index, weight = _stencil(vf, state, counter)
    return (vf.values.flatten()[index] * weight).sum(-1)


def value_iteration(
    env: MountainCar | ModifiedMountainCar,
    positions: int = 300,
    velocities: int = 300,
    *,
    velocity_bound: float | None = None,
    tol: float = 1e-7,
    max_iter: int = 100_000,
) -> ValueFunction:
    """Minimum-time value iteration for a (Modified) Mountain Car's own dynamics.

    Args:
        env: the environment whose dynamics and goal are solved (its batch is unused).
        positions, velocities: grid sizes P and Q.
        velocity_bound: the grid covers ẋ ∈ [−bound, bound]; default 3.0 for the thesis
            dynamics (its speeds stay below 2.7), 0.07 for Gymnasium's.
        tol: stop when no value changes by more than ``tol`` steps.
    """
    periodic = isinstance(env, ModifiedMountainCar)
    if periodic:
        xs = env.x_low + env.period * torch.arange(positions, dtype=torch.float64) / positions
        levels = env.goal_steps
    else:
        upper = env.x_max if env.dynamics == "gymnasium" else env.x_goal
        xs = torch.linspace(env.x_min, upper, positions, dtype=torch.float64)
        levels = 1
    if velocity_bound is None:
        velocity_bound = 0.07 if getattr(env, "dynamics", "thesis") == "gymnasium" else 3.0
    vs = torch.linspace(-velocity_bound, velocity_bound, velocities, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2)
    values = torch.zeros(levels, positions, velocities, dtype=torch.float64)
    vf = ValueFunction(env, xs, vs, values, 0, periodic)

    # Precompute, for every (counter, action), each grid point's stencil into V(s').
    stencils = []
    for c in range(levels):
        counter = torch.full((len(grid),), c, dtype=torch.int64)
        for force in ACTION_VALUES:
            nxt = env.advance(grid, torch.full((len(grid),), force, dtype=torch.float64))
            done, next_counter = _terminal(env, nxt, counter)
            index, weight = _stencil(vf, nxt, next_counter.clamp(max=levels - 1))
            stencils.append((index, torch.where(done[:, None], 0.0, weight)))
    index = torch.stack([i for i, _ in stencils]).view(levels, 3, -1, 4)
    weight = torch.stack([w for _, w in stencils]).view(levels, 3, -1, 4)

    for iteration in range(1, max_iter + 1):
        q = 1.0 + (vf.values.flatten()[index] * weight).sum(-1)  # (C, 3, P·Q)
        new = q.min(1).values.view(levels, positions, velocities)
        change = float((new - vf.values).abs().max())
        vf.values, vf.iterations = new, iteration
        if change < tol:
            break
    return vf


@torch.no_grad()
def greedy_rollout(
    vf: ValueFunction,
    env: MountainCar | ModifiedMountainCar,
    *,
    max_steps: int = 10_000,
) -> torch.Tensor:
    """Run the greedy policy of ``vf`` from ``env``'s current states to the goal.

    Returns the steps each element took (B,) int64 (``max_steps`` if it never arrived).
    The environment is stepped in place; reset it first to draw start states.
    """
    steps = torch.full((env.num_envs,), max_steps, dtype=torch.int64)
    active = torch.ones(env.num_envs, dtype=torch.bool)
    counter = torch.zeros(env.num_envs, dtype=torch.int64)
    for t in range(1, max_steps + 1):
        if isinstance(env, ModifiedMountainCar):
            counter = env.in_goal
        action = vf.policy(env.full_state, counter)
        _, _, terminated, _, _ = env.step(action)
        steps = torch.where(active & terminated, t, steps)
        active &= ~terminated
        if not bool(active.any()):
            break
    return steps


@dataclass
class OptimumReport:
    """The optimum of one configuration: mean steps to goal and the EPT it implies."""

    grid: int
    iterations: int
    mean_steps: float
    escapes_per_1000_steps: float


def mountain_car_optimum(
    grid: int = 300, starts: int = 10_000, seed: int = 0, **env_kwargs
) -> OptimumReport:
    """Optimal mean steps-to-goal from x₀ ~ U[start_low, start_high], ẋ₀ = 0, and the
    EPT = 1000 / mean steps it implies, for ``MountainCar(**env_kwargs)``."""
    vf = value_iteration(MountainCar(1, **env_kwargs), grid, grid)
    env = MountainCar(starts, seed=seed, **env_kwargs)
    steps = greedy_rollout(vf, env).double()
    mean = float(steps.mean())
    return OptimumReport(grid, vf.iterations, mean, 1000.0 / mean)


def modified_mountain_car_optimum(grid: int = 300, **env_kwargs) -> OptimumReport:
    """Optimal steps per goal from the valley floor for ``ModifiedMountainCar(**kw)``."""
    vf = value_iteration(ModifiedMountainCar(1, **env_kwargs), grid, grid)
    env = ModifiedMountainCar(1, **env_kwargs)
    steps = float(greedy_rollout(vf, env)[0])
    return OptimumReport(grid, vf.iterations, steps, 1000.0 / steps)


def acrobot_energy_pumping(env: Acrobot) -> torch.Tensor:
    """A full-state heuristic for Acrobot (an upper bound, not an optimum): torque in the
    direction of the actuated joint's velocity θ̇₂. The motor's power is τ θ̇₂, so this
    adds energy at every step. Action indices (B,)."""
    return torch.where(env.full_state[:, 3] >= 0, 2, 0)


def acrobot_heuristic_steps(max_steps: int = 5000, **env_kwargs) -> int:
    """Steps the energy-pumping heuristic takes from the dead hang to the goal."""
    env = Acrobot(1, max_steps=None, **env_kwargs)
    for t in range(1, max_steps + 1):
        _, _, terminated, _, _ = env.step(acrobot_energy_pumping(env))
        if bool(terminated[0]):
            return t
    return max_steps


@dataclass
class SearchReport:
    """The shortest action sequence a search found from the start to the goal: an upper
    bound on the minimum time (it is a feasible sequence), with the search's settings."""

    steps: int | None
    actions: list[int]
    beam: int
    resolution: float
    expanded: int


@torch.no_grad()
def acrobot_minimum_time(
    height: float = 1.0,
    *,
    beam: int = 20_000,
    resolution: float = 0.05,
    max_steps: int = 300,
    **env_kwargs,
) -> SearchReport:
    """Breadth-first search over action sequences from the dead hang to the tip above
    ``height``, on the environment's own dynamics (``Acrobot(**env_kwargs)``).

    Each level expands every kept state by the three torques. States that fall into the
    same cell of a grid over (θ₁, θ₂, θ̇₁, θ̇₂) (angles wrapped, cell side ``resolution``
    radians and ``resolution``·4 rad/s) are merged, keeping the one of highest energy, and
    at most ``beam`` states survive (the highest energies). Merging and the beam can only
    lose solutions, so the result is an upper bound on the minimum time; refine
    ``resolution`` and ``beam`` until it stops improving (:func:`acrobot_yardstick`). With
    ``beam`` large enough to keep every state of every level and no merging it is an
    exhaustive search.
    """
    env = Acrobot(1, max_steps=None, **env_kwargs)
    states = env.full_state.clone()  # (K, 4)
    history = torch.zeros(1, 0, dtype=torch.int64)  # the action sequences of the states
    forces = torch.tensor(env.action_values, dtype=states.dtype)
    expanded = 0
    for depth in range(1, max_steps + 1):
        K = len(states)
        parents = states.repeat_interleave(3, 0)
        torque = forces.repeat(K)
        children = env.advance(parents, torque)
        actions = torch.arange(3).repeat(K)
        paths = torch.cat([history.repeat_interleave(3, 0), actions[:, None]], 1)
        expanded += len(children)
        goal = env.tip_height(children) > height
        if bool(goal.any()):
            first = int(goal.nonzero()[0, 0])
            return SearchReport(depth, paths[first].tolist(), beam, resolution, expanded)
        energy = env.energy(children)
        if resolution > 0:
            wrapped = torch.remainder(children[:, :2] + math.pi, 2 * math.pi)
            cells = torch.cat([wrapped / resolution, children[:, 2:] / (4 * resolution)], 1)
            cells = cells.floor().long()
            order = torch.argsort(energy, descending=True)
            _, first_of_cell = _unique_first(cells[order])
            keep = order[first_of_cell]
        else:
            keep = torch.arange(len(children))
        if len(keep) > beam:
            keep = keep[torch.topk(energy[keep], beam).indices]
        states, history = children[keep], paths[keep]
    return SearchReport(None, [], beam, resolution, expanded)


def _unique_first(rows: torch.Tensor):
    """The distinct rows of an int tensor and the index of each one's first occurrence."""
    unique, inverse = torch.unique(rows, dim=0, return_inverse=True)
    first = torch.full((len(unique),), len(rows), dtype=torch.int64)
    first.scatter_reduce_(0, inverse, torch.arange(len(rows)), reduce="amin")
    return unique, first


def acrobot_yardstick(
    height: float = 1.0,
    *,
    settings=((0.1, 2000), (0.1, 10_000), (0.05, 10_000), (0.05, 40_000)),
    **env_kwargs,
) -> tuple[int | None, list[SearchReport]]:
    """:func:`acrobot_minimum_time` over several grids and beams: the fewest steps any of
    them found (each is a feasible sequence, so the least is the tightest upper bound),
    and the reports.

    Refinement is not monotone: at a fine grid with a beam that cannot hold every cell,
    the beam fills with near-duplicates of high energy and loses the diverse states the
    shortest swing needs (measured: cells of 0.025 rad with a beam of 40 000 find 72 steps
    on the semi-implicit integrator where the other settings find 63)."""
    reports = [
        acrobot_minimum_time(height, resolution=r, beam=b, **env_kwargs) for r, b in settings
    ]
    found = [r.steps for r in reports if r.steps is not None]
    return (min(found) if found else None), reports


__all__ = [
    "OptimumReport",
    "SearchReport",
    "ValueFunction",
    "acrobot_energy_pumping",
    "acrobot_heuristic_steps",
    "acrobot_minimum_time",
    "acrobot_yardstick",
    "greedy_rollout",
    "modified_mountain_car_optimum",
    "mountain_car_optimum",
    "value_iteration",
]
