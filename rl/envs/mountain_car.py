"""Mountain Car (thesis ch. 4.1) and Modified Mountain Car (ch. 6.1), batched."""

from __future__ import annotations

import math

import torch

from torch_esn import checks

from .base import BatchedEnv

INTEGRATORS = ("semi-implicit", "explicit")


def _positive(name: str, value) -> float:
    value = checks.finite_number(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value}")
    return value


def _check_choice(name, value, options):
    if value not in options:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value


class _CarPhysics:
    """ẍ = −b ẋ − g m cos(3x) + a τ / m on the hill y = sin(3x) (eq. 4.1, sign corrected)."""

    def _init_physics(self, friction, gravity, mass, force, dt, integrator):
        self.friction = checks.finite_number("friction", friction, minimum=0.0)
        self.gravity = checks.finite_number("gravity", gravity, minimum=0.0)
        self.mass = _positive("mass", mass)
        self.force = checks.finite_number("force", force)
        self.dt = _positive("dt", dt)
        self.integrator = _check_choice("integrator", integrator, INTEGRATORS)

    def acceleration(self, x, v, a):
        return (
            -self.friction * v
            - self.gravity * self.mass * torch.cos(3 * x)
            + a * (self.force / self.mass)
        )

    @property
    def observation(self) -> torch.Tensor:
        """x (B, 1) with ``observe="position"``, (x, ẋ) (B, 2) with ``"full"``."""
        return self.full_state[:, :1] if self.observe == "position" else self.full_state

    def _integrate(self, x, v, a):
        if self.integrator == "semi-implicit":  # velocity first, then position with it
            v = v + self.dt * self.acceleration(x, v, a)
            return x + self.dt * v, v
        return x + self.dt * v, v + self.dt * self.acceleration(x, v, a)


class MountainCar(_CarPhysics, BatchedEnv):
    r"""The Mountain Car of the thesis (ch. 4.1), B copies at once.

    State (x, ẋ); ``dynamics="thesis"``:

    .. math:: \ddot x = -b\dot x - g m \cos 3x + a\tau/m

    with b = 0.3, g = 9.8, m = 0.2, τ = 0.2, Δt = 0.1. The minus sign on gravity corrects
    eq. 4.1, whose + makes the valley floor x = −π/6 unstable (the hill is y = sin 3x).
    Semi-implicit Euler by default (velocity, then position with the new velocity);
    ``integrator="explicit"`` reads eq. 2.8 literally. Inelastic wall: x ≤ −1.2
    ⇒ x = −1.2, ẋ = 0. Goal x ≥ 0.5, reward −1 per step and 0 on the goal. Start
    x₀ ~ U[−1.2, 0.5], ẋ₀ = 0.

    ``dynamics="gymnasium"`` reproduces Gymnasium's ``MountainCar-v0`` instead (force 0.001,
    gravity 0.0025, speed clipped to ±0.07, position to [−1.2, 0.6], goal x ≥ 0.5 with
    ẋ ≥ 0, start U[−0.6, −0.4], reward −1 on every step including the last).

    Args:
        num_envs: B. observe: ``"position"`` (x, the thesis's non-Markovian view) or
            ``"full"`` (x, ẋ). friction, gravity, mass, force, dt: the constants.
        start_low, start_high: the start distribution of x.
        seed, max_steps, device, dtype: see :class:`BatchedEnv`.
    """

    state_size = 2
    _state_attributes = ("x_goal",)

    def __init__(
        self,
        num_envs: int = 1,
        *,
        dynamics: str = "thesis",
        integrator: str = "semi-implicit",
        observe: str = "position",
        friction: float = 0.3,
        gravity: float = 9.8,
        mass: float = 0.2,
        force: float = 0.2,
        dt: float = 0.1,
        x_min: float = -1.2,
        x_goal: float = 0.5,
        start_low: float | None = None,
        start_high: float | None = None,
        **kwargs,
    ) -> None:
        self.dynamics = _check_choice("dynamics", dynamics, ("thesis", "gymnasium"))
        self.observe = _check_choice("observe", observe, ("position", "full"))
        self._init_physics(friction, gravity, mass, force, dt, integrator)
        self.x_min = checks.finite_number("x_min", x_min)
        self.x_goal = checks.finite_number("x_goal", x_goal)
        if dynamics == "gymnasium":
            self.goal_reward = -1.0
            self.gym_force, self.gym_gravity, self.max_speed, self.x_max = 0.001, 0.0025, 0.07, 0.6
            default_low, default_high = -0.6, -0.4
        else:
            default_low, default_high = x_min, x_goal
        self.start_low = checks.finite_number(
            "start_low", default_low if start_low is None else start_low
        )
        self.start_high = checks.finite_number(
            "start_high", default_high if start_high is None else start_high
        )
        if self.start_low > self.start_high:
            raise ValueError(
                f"start_low must not exceed start_high, got {self.start_low}, {self.start_high}"
            )
        super().__init__(num_envs, **kwargs)

    def _initial_state(self, mask):
        x = self.start_low + (self.start_high - self.start_low) * self.rng.uniform(mask, self.dtype)
        return torch.stack([x, torch.zeros_like(x)], -1)

    def advance(self, state, a):
        x, v = state.unbind(-1)
        if self.dynamics == "gymnasium":  # the operations of MountainCarEnv.step, in order
            v = v + (a * self.gym_force + torch.cos(3 * x) * (-self.gym_gravity))
            v = v.clamp(-self.max_speed, self.max_speed)
            x = (x + v).clamp(self.x_min, self.x_max)
            v = torch.where((x == self.x_min) & (v < 0), 0.0, v)
        else:
            x, v = self._integrate(x, v, a)
            wall = x <= self.x_min
            x = torch.where(wall, self.x_min, x)
            v = torch.where(wall, 0.0, v)
        return torch.stack([x, v], -1)

    def render(self, index: int = 0):
        from .render import hill

        top = self.x_max if self.dynamics == "gymnasium" else 0.6
        x = float(self.full_state[index, 0])
        return hill(x, self.x_goal, top, (self.x_min, top))

    def at_goal(self, state):
        if self.dynamics == "gymnasium":
            return (state[:, 0] >= self.x_goal) & (state[:, 1] >= 0)
        return state[:, 0] >= self.x_goal


class ModifiedMountainCar(_CarPhysics, BatchedEnv):
    r"""The Modified Mountain Car of ch. 6.1: a single-pendulum swing-up on the hill.

    The physics of :class:`MountainCar` without the wall, Δt = 0.05, and x wrapped onto
    one period of the hill, [−π/6, π/2) (the thesis's [−0.524, 1.572)); the hill's peak is
    at π/6 ≈ 0.523. Goal: 0.373 < x < 0.673 for ``goal_steps`` consecutive steps
    (T_goal; 3 steps is the thesis's 0.15 s). ``goal_steps`` may be changed during training
    (goal shaping: 3, 5, 6, 7, 8, 9, 10). Every episode starts at rest at the valley floor,
    the thesis's x = 1.572 ≡ −π/6.
    """

    state_size = 2
    _state_attributes = ("goal_steps",)

    def __init__(
        self,
        num_envs: int = 1,
        *,
        goal_steps: int = 3,
        goal_low: float = 0.373,
        goal_high: float = 0.673,
        integrator: str = "semi-implicit",
        observe: str = "position",
        friction: float = 0.3,
        gravity: float = 9.8,
        mass: float = 0.2,
        force: float = 0.2,
        dt: float = 0.05,
        **kwargs,
    ) -> None:
        self.observe = _check_choice("observe", observe, ("position", "full"))
        self._init_physics(friction, gravity, mass, force, dt, integrator)
        self.goal_steps = goal_steps
        self.goal_low = checks.finite_number("goal_low", goal_low)
        self.goal_high = checks.finite_number("goal_high", goal_high)
        if self.goal_low >= self.goal_high:
            raise ValueError(f"goal_low must be below goal_high, got {goal_low}, {goal_high}")
        self.x_low, self.period = -math.pi / 6, 2 * math.pi / 3
        self.in_goal = None
        super().__init__(num_envs, **kwargs)

    @property
    def goal_steps(self) -> int:
        return self._goal_steps

    @goal_steps.setter
    def goal_steps(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"goal_steps must be a positive integer, got {value!r}")
        self._goal_steps = value

    def wrap(self, x: torch.Tensor) -> torch.Tensor:
        return torch.remainder(x - self.x_low, self.period) + self.x_low

    def _initial_state(self, mask):
        return torch.tensor([self.x_low, 0.0], dtype=self.dtype, device=self.device).expand(
            self.num_envs, 2
        )

    def _on_reset(self, mask):
        zeros = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)
        self.in_goal = zeros if self.in_goal is None else torch.where(mask, 0, self.in_goal)

    def _extra_state(self) -> dict:
        return {"in_goal": self.in_goal.clone()}

    def _load_extra_state(self, state: dict) -> None:
        self.in_goal = state["in_goal"].to(self.device).clone()

    def advance(self, state, a):
        x, v = self._integrate(*state.unbind(-1), a)
        return torch.stack([self.wrap(x), v], -1)

    def render(self, index: int = 0):
        from .render import hill

        x = float(self.full_state[index, 0])
        return hill(x, self.goal_low, self.goal_high, (self.x_low, self.x_low + self.period))

    def at_goal(self, state):
        """Whether positions lie inside the goal region (the episode ends after
        ``goal_steps`` steps there in a row)."""
        x = state[:, 0]
        return (x > self.goal_low) & (x < self.goal_high)

    def _goal_step(self, state):
        self.in_goal = torch.where(self.at_goal(state), self.in_goal + 1, 0)
        return self.in_goal >= self.goal_steps
