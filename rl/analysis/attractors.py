r"""Attractor analysis of a learned policy (thesis ch. 4.4–4.5): closed-loop fixed points
of the Mountain Car at rest, their stability classes, and their mobility during training.

A greedy policy π(x, ẋ) closes the loop ẍ = f(x, ẋ, π(x, ẋ)). Its fixed points are where
the car can rest: ẋ = 0 and ẍ = 0. On a grid x₀ < x₁ < … < x_{G−1} the analysis evaluates

.. math:: f_g = f(x_g, 0, \pi(x_g, 0)),

puts a fixed point in cell [x_g, x_{g+1}) wherever f changes sign there (or f_g = 0), at the
linear interpolate x* = x_g − f_g (x_{g+1} − x_g) / (f_{g+1} − f_g), and classifies it by
the signs of the acceleration after perturbing the velocity by ∓ε (eq. 4.4):

.. math:: \operatorname{sign}\bigl(f(x^*, -\varepsilon, \pi), f(x^*, +\varepsilon, \pi)\bigr) =
    \begin{cases} (+, -) & \text{stable} \\ (-, +) & \text{unstable} \\
    \text{equal signs} & \text{semi-stable.} \end{cases}

A sign change the policy makes by switching action between neighbouring points is a fixed
point too: the thesis's saddle at x ≈ 0.4 (two opposing semi-stable points) is one. The
thesis uses a 0.1 grid of x on [−1.2, 0.5] and ε = Δẋ = 0.1 (ch. 4.4); so do the defaults.
A mobility event is a change of a cell's class (appearance, disappearance or change of
stability) between successive records (ch. 4.5); the records over training are the
bifurcation diagram (Fig. 4.6, 4.8).

Everything is batched over the B trials of a critic: results are dense (B, G − 1) tensors
over the grid's cells, with class code 0 where a cell holds no fixed point. Critics with a
full-state ``q_at(states)`` (``TableCritic``, single-frame ``FNNCritic``) have a greedy
policy here; a position-only ``ESNCritic`` is analysed by the probe of ch. 5.2.1
(:func:`probe_fixed_points`). Ties go to the lowest action index (the trainers break ties
at random, so a tied state has no single greedy action).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from ..critics.protocol import EchoStateCritic, FullStateCritic, require

NONE = 0  # the class code of a cell without a fixed point
STABLE = 1
UNSTABLE = 2
SEMI_STABLE = 3
CLASS_NAMES = {NONE: "none", STABLE: "stable", UNSTABLE: "unstable", SEMI_STABLE: "semi-stable"}

# the thesis's grid (ch. 4.4): x ∈ [−1.2, 0.5] in steps of 0.1
THESIS_GRID = (-1.2, 0.5, 18)

Policy = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class FixedPoints:
    """Fixed points of B closed loops on one grid.

    Attributes:
        grid: (G,) positions x_g.
        location: (B, G − 1) x* of the fixed point in each cell, NaN where there is none.
        kind: (B, G − 1) int8 class code (``NONE``, ``STABLE``, ``UNSTABLE``, ``SEMI_STABLE``).
    """

    grid: torch.Tensor
    location: torch.Tensor
    kind: torch.Tensor

    def count(self) -> torch.Tensor:
        """Fixed points per trial, (B,)."""
        return (self.kind != NONE).sum(-1)

    def points(self, trial: int) -> list[tuple[float, str]]:
        """Trial ``trial``'s fixed points as (x*, class name), left to right."""
        kind, location = self.kind[trial], self.location[trial]
        cells = torch.nonzero(kind != NONE).flatten().tolist()
        return [(float(location[c]), CLASS_NAMES[int(kind[c])]) for c in cells]


@dataclass
class FixedPointRecords:
    """Fixed points recorded every ``every`` training steps: the bifurcation diagram.

    Attributes:
        steps: (R,) training steps at which each record was taken.
        location, kind: (R, B, G − 1), as in :class:`FixedPoints`.
        goals: (steps // log_every, B) the trainer's goal records over the same run.
    """

    grid: torch.Tensor
    steps: torch.Tensor
    location: torch.Tensor
    kind: torch.Tensor
    goals: torch.Tensor

    def mobility(self) -> torch.Tensor:
        """Mobility events between successive records per trial, (R − 1, B)."""
        return mobility_events(self.kind)


def check_grid(grid) -> torch.Tensor:
    """A (G,) float64 grid, strictly increasing with G ≥ 2, from a tensor or (low, high, G)."""
    if isinstance(grid, tuple) and len(grid) == 3 and not isinstance(grid[0], torch.Tensor):
        low, high, points = grid
        if isinstance(points, bool) or not isinstance(points, int) or points < 2:
            raise ValueError(f"grid's number of points must be an integer ≥ 2, got {points!r}")
        if not float(low) < float(high):
            raise ValueError(f"grid's low must be below its high, got ({low}, {high})")
        return torch.linspace(float(low), float(high), points, dtype=torch.float64)
    grid = torch.as_tensor(grid, dtype=torch.float64)
    if grid.dim() != 1 or len(grid) < 2:
        raise ValueError(f"grid must be 1-D with at least 2 points, got shape {tuple(grid.shape)}")
    if not bool(torch.isfinite(grid).all()) or not bool((grid.diff() > 0).all()):
        raise ValueError("grid must be finite and strictly increasing")
    return grid


def greedy_policy(critic) -> Policy:
    """The critic's greedy action index at full states (B, G, 2) → (B, G) int64; ties go to
    the lowest index. Needs a critic with ``q_at`` (table, single-frame FNN)."""
    if not isinstance(critic, FullStateCritic):
        raise TypeError(
            f"{type(critic).__name__} has no full-state q_at(states): the fixed-point "
            "analysis needs a full-state critic (rl.critics.FullStateCritic: TableCritic, "
            "FNNCritic with frames=1)"
        )
    return lambda states: critic.q_at(states).argmax(-1)


def classify(before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """Eq. 4.4's class from the accelerations after −ε and +ε velocity perturbations."""
    sb, sa = torch.sign(before), torch.sign(after)
    kind = torch.full(before.shape, SEMI_STABLE, dtype=torch.int8, device=before.device)
    kind[(sb > 0) & (sa < 0)] = STABLE
    kind[(sb < 0) & (sa > 0)] = UNSTABLE
    return kind


def sign_changes(x: torch.Tensor, f: torch.Tensor):
    """Where f (B, G) on the grid x (B, G) changes sign in cell [x_g, x_{g+1}) (or is 0 at
    x_g): ``(crossing, location, at)``, (B, G − 1) each — the mask, the linear interpolate
    x* = x_g − f_g (x_{g+1} − x_g) / (f_{g+1} − f_g) (NaN where none), and x* with the
    cell's left edge where there is none (a finite point to evaluate anything at)."""
    left, right = f[:, :-1], f[:, 1:]
    crossing = (left == 0) | (left * right < 0)
    slope = torch.where(left * right < 0, right - left, torch.ones_like(left))
    at = torch.where(crossing, x[:, :-1] - left * x.diff(dim=-1) / slope, x[:, :-1])
    location = torch.where(crossing, at, torch.full_like(at, float("nan")))
    return crossing, location, at


def fixed_points(
    env, policy: Policy, grid=THESIS_GRID, *, perturbation: float = 0.1
) -> FixedPoints:
    """Closed-loop fixed points of ``policy`` on ``env``'s car dynamics (module docstring).

    Args:
        env: a car environment (``MountainCar``, ``ModifiedMountainCar``) whose
            ``acceleration(x, v, a)`` and ``action_values`` define f; its B is the batch.
        policy: action indices at states, (B, G, 2) → (B, G) (e.g. :func:`greedy_policy`).
        grid: (G,) positions or (low, high, G); default the thesis's 0.1 grid.
        perturbation: ε, the velocity perturbation of eq. 4.4.
    """
    if isinstance(perturbation, bool) or not float(perturbation) > 0:
        raise ValueError(f"perturbation must be a positive number, got {perturbation!r}")
    acceleration = closed_loop_acceleration(env, policy)
    grid = check_grid(grid)
    B = env.num_envs
    x = grid.to(device=env.device).expand(B, -1).contiguous()
    f = acceleration(x, torch.zeros_like(x))  # (B, G)
    crossing, location, at = sign_changes(x, f)
    eps = torch.full_like(at, float(perturbation))
    kind = classify(acceleration(at, -eps), acceleration(at, eps))
    kind = torch.where(crossing, kind, torch.zeros_like(kind))
    return FixedPoints(grid=grid, location=location, kind=kind)


def closed_loop_acceleration(env, policy: Policy) -> Callable:
    """ẍ = f(x, ẋ, π(x, ẋ)) of a car environment under ``policy``: a function of positions
    and velocities (B, G) → (B, G)."""
    if not hasattr(env, "acceleration") or not hasattr(env, "action_values"):
        raise TypeError(
            f"env must have acceleration(x, v, a) and action_values (a car environment), "
            f"got {type(env).__name__}"
        )
    forces = torch.as_tensor(env.action_values, dtype=torch.float64)

    def acceleration(x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        actions = policy(torch.stack([x, v], -1))
        if actions.shape != x.shape:
            raise ValueError(
                f"policy must return action indices of shape {tuple(x.shape)}, got "
                f"{tuple(actions.shape)}"
            )
        a = forces.to(actions.device)[actions.long()].to(x)
        return env.acceleration(x, v, a)

    return acceleration


def rest_acceleration(env, policy: Policy, grid=THESIS_GRID) -> torch.Tensor:
    """ẍ at rest, f(x_g, 0, π(x_g, 0)), on the grid (B, G): the curve whose sign changes
    are :func:`fixed_points` (Fig. 4.5)."""
    grid = check_grid(grid)
    x = grid.to(device=env.device).expand(env.num_envs, -1).contiguous()
    return closed_loop_acceleration(env, policy)(x, torch.zeros_like(x))


@torch.no_grad()
def phase_portrait(env, policy: Policy, starts: torch.Tensor, steps: int = 400) -> torch.Tensor:
    """Closed-loop paths of each trial's ``policy`` from S start states (Fig. 4.7, 4.9):
    (steps + 1, B, S, 2) states (x, ẋ) under ``env``'s dynamics, NaN after a path reaches
    the goal (the environment's own test). ``starts``: (S, 2). The environment itself is
    not stepped."""
    needs = ("advance", "at_goal", "action_values", "x_goal")
    if not all(hasattr(env, name) for name in needs):
        raise TypeError(f"env must be a Mountain Car environment, got {type(env).__name__}")
    starts = torch.as_tensor(starts, dtype=torch.float64)
    if starts.dim() != 2 or starts.shape[-1] != 2:
        raise ValueError(f"starts must be (S, 2) states (x, ẋ), got {tuple(starts.shape)}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    forces = torch.as_tensor(env.action_values, dtype=torch.float64, device=env.device)
    state = starts.to(env.device).expand(env.num_envs, -1, -1).clone()  # (B, S, 2)
    done = torch.zeros(state.shape[:2], dtype=torch.bool, device=env.device)
    paths = [state.clone()]
    for _ in range(steps):
        actions = policy(state)
        if actions.shape != state.shape[:2]:
            raise ValueError(
                f"policy must return action indices of shape {tuple(state.shape[:2])}, got "
                f"{tuple(actions.shape)}"
            )
        state = torch.where(done.unsqueeze(-1), state, env.advance(state, forces[actions.long()]))
        paths.append(torch.where(done.unsqueeze(-1), float("nan"), state))
        # the environment's own goal test (Gymnasium's dynamics also need ẋ ≥ 0)
        done |= env.at_goal(state.reshape(-1, 2)).view(done.shape)
    return torch.stack(paths)


@torch.no_grad()
def probe_fixed_points(env, critic, grid=THESIS_GRID) -> FixedPoints:
    """Fixed points of a position-only ESN critic's closed loop by the probe of ch. 5.2.1,
    for all B trials at once.

    A critic that sees x only has no Q at (x, ẋ ± ε): its action depends on its echo state.
    So, at each grid point x_g: the echo state starts an episode there (the critic's own
    ``reset``), the greedy action is taken from (x_g, 0), and the velocity v₁ of that first
    iterate stands for the acceleration; fixed points are its sign changes, interpolated
    as in :func:`fixed_points`. Stability: from a fixed point x*, the strongest negative
    and positive actions are pushed for one step (the stand-ins for ∓Δẋ), the critic then
    acts greedily for a second step, and the signs of the velocity change between the two
    iterates are classified by eq. 4.4. The critic's echo state is restored afterwards; the
    environment is not stepped (its dynamics are evaluated apart from its state).
    """
    require(critic, EchoStateCritic, "the probe of fixed points (an ESN critic)")
    if not hasattr(env, "advance") or not hasattr(env, "action_values"):
        raise TypeError(f"env must be a car environment, got {type(env).__name__}")
    echo = critic.echo_state
    grid = check_grid(grid).to(device=echo.device, dtype=echo.dtype)
    saved, saved_choice = echo.clone(), critic.pending_choice()
    forces = torch.as_tensor(env.action_values, dtype=echo.dtype, device=echo.device)
    B = echo.shape[0]

    def start(x):  # (B,) positions: an episode starts there, at rest
        critic.reset(None, x.unsqueeze(-1))
        return torch.stack([x, torch.zeros_like(x)], -1)

    def act(state, action=None):  # one iterate from ``state``; greedy unless ``action``
        q = critic.q_values(state[:, :1])
        action = q.argmax(-1) if action is None else action
        critic.commit(action)
        return env.advance(state, forces[action])

    try:
        f = torch.stack([act(start(grid[g].expand(B)))[:, 1] for g in range(len(grid))], -1)
        x = grid.expand(B, -1)
        crossing, location, at = sign_changes(x, f)
        pushes = (int(forces.argmin()), int(forces.argmax()))  # −Δẋ, +Δẋ
        change = []
        for push in pushes:
            per_cell = []
            for c in range(at.shape[1]):
                first = act(start(at[:, c]), torch.full((B,), push, device=at.device))
                second = act(first)
                per_cell.append(second[:, 1] - first[:, 1])
            change.append(torch.stack(per_cell, -1))
        kind = classify(*change)
        kind = torch.where(crossing, kind, torch.zeros_like(kind))
    finally:
        critic.echo_state.copy_(saved)
        critic.restore_pending_choice(saved_choice)
    return FixedPoints(grid=grid.to(torch.float64), location=location.double(), kind=kind)


def mobility_events(kind: torch.Tensor) -> torch.Tensor:
    """Cells whose class changed between successive records, per trial: (R, B, G − 1) class
    codes → (R − 1, B) counts."""
    if not isinstance(kind, torch.Tensor) or kind.dim() != 3 or len(kind) < 2:
        got = tuple(kind.shape) if isinstance(kind, torch.Tensor) else type(kind).__name__
        raise ValueError(f"kind must have shape (R ≥ 2, B, cells), got {got}")
    return (kind[1:] != kind[:-1]).sum(-1)


def record_fixed_points(
    trainer,
    steps: int,
    *,
    every: int = 1000,
    grid=THESIS_GRID,
    perturbation: float = 0.1,
    restarts: Sequence[int] = (),
    shaping=None,
) -> FixedPointRecords:
    """Train ``trainer`` to ``steps`` steps, recording the fixed points of its critic's
    greedy policy before training and every ``every`` steps (ch. 4.5: every 1000 steps):
    by :func:`fixed_points` for a full-state critic (one with ``q_at``), by
    :func:`probe_fixed_points` for an ESN critic.

    The run is the same as ``trainer.run(steps, restarts, shaping)``: training goes on in
    chunks, and the analysis reads the critic without changing it or any random stream.
    """
    if isinstance(every, bool) or not isinstance(every, int) or every <= 0:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    grid = check_grid(grid)
    if isinstance(trainer.critic, FullStateCritic):  # eq. 4.4 directly
        policy = greedy_policy(trainer.critic)
        analyse = functools.partial(
            fixed_points, trainer.env, policy, grid, perturbation=perturbation
        )
    else:  # a position-only ESN: the probe of ch. 5.2.1
        analyse = functools.partial(probe_fixed_points, trainer.env, trainer.critic, grid)
    records, marks = [analyse()], [trainer.step_count]
    while trainer.step_count < steps:
        trainer.run(min(trainer.step_count + every, steps), restarts, shaping)
        records.append(analyse())
        marks.append(trainer.step_count)
    return FixedPointRecords(
        grid=grid,
        steps=torch.tensor(marks),
        location=torch.stack([r.location for r in records]).cpu(),
        kind=torch.stack([r.kind for r in records]).cpu(),
        goals=trainer.recorder.records,
    )
