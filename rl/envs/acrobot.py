"""The Acrobot (Sutton 1996; thesis ch. 6.2), batched."""

from __future__ import annotations

import math

import torch

from torch_esn import checks

from .base import BatchedEnv

INTEGRATORS = ("rk4", "semi-implicit", "explicit")


class Acrobot(BatchedEnv):
    r"""Sutton's acrobot: two links, torque on the middle joint only.

    State in Gymnasium's order and convention, (θ₁, θ₂, θ̇₁, θ̇₂): θ₁ = 0 hanging down,
    θ₂ relative to link 1. Equations of motion as in Sutton & Barto (and Gymnasium's
    ``book_or_nips="book"``), m₁ = m₂ = 1, l₁ = l₂ = 1, centres of mass 0.5, moments of
    inertia 1, g = 9.8; velocities bounded to ±4π and ±9π.

    Integrators (the thesis follows Sutton: ``substeps`` = 4 Euler steps of 0.05 s per 0.2 s
    control step, velocities bounded after each substep):

    * ``"rk4"`` (default): one RK4 step of ``dt`` = 0.2 s, velocities bounded after it, as
      Gymnasium's ``Acrobot-v1`` integrates (with ``wrap_angles=True`` and
      ``start="gymnasium"`` this is that environment). Its error only ever takes energy
      away: with zero torque over 10⁴ control steps (twice the episode cap) the energy never
      rises above its start by more than 0.001 from θ₁ = 1 rad at rest, nor by more than
      0.6 from 100 random states (angles uniform, velocities within ±2 rad/s), and it loses
      about 1.5 in 1000 steps. A dissipative integrator can make a learner look worse,
      never better, which is why it is the default; it keeps Sutton's 0.2 s control step;
    * ``"semi-implicit"``: each substep updates the velocities first and then the angles
      with the new velocities. It is not symplectic here — the mass matrix depends on θ₂,
      so the Hamiltonian is not separable — and has no energy bound: over 10⁴ free control
      steps its energy rises by 17 from θ₁ = 1 rad at rest (to +6.4, enough to lift the tip
      to height 1 without a push), by a median of 12 and up to 480 from random states;
    * ``"explicit"``: the eq. 2.8 Euler step read literally (angles and velocities from the
      old state). It pumps energy into the pendulum — from θ₁ = 1 rad at rest the energy
      rises from −10.6 to +101 in 200 steps with zero torque, so the acrobot swings itself
      up; results on it measure the integrator, not learning. Kept for comparison only.

    Angles are not wrapped by default (the thesis's observation is unwrapped).
    ``observe="angles"`` gives (θ₁, θ₂) in this convention, or with
    ``angle_convention="thesis"`` the thesis's (θ₁ + π, θ₁ + θ₂ + π): both links measured
    from upright, so the dead hang is (π, π) (ch. 6.2.1). Goal: the tip more than
    ``height`` above the pivot, −cos θ₁ − cos(θ₁ + θ₂) > height (1.0; shaped 0.5, 0.7,
    0.9, 1.0 in the thesis; changeable during training). Start at rest in the dead hang,
    or ``start="gymnasium"``: each coordinate U[−0.1, 0.1].
    """

    state_size = 4
    gravity = 9.8
    _state_attributes = ("height",)

    def __init__(
        self,
        num_envs: int = 1,
        *,
        integrator: str = "rk4",
        substeps: int = 4,
        dt: float = 0.2,
        height: float = 1.0,
        start: str = "rest",
        wrap_angles: bool = False,
        observe: str = "angles",
        angle_convention: str = "gymnasium",
        max_steps: int | None = 5000,
        **kwargs,
    ) -> None:
        for name, value, options in (
            ("integrator", integrator, INTEGRATORS),
            ("start", start, ("rest", "gymnasium")),
            ("observe", observe, ("angles", "full")),
            ("angle_convention", angle_convention, ("gymnasium", "thesis")),
        ):
            if value not in options:
                raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps <= 0:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        dt = checks.finite_number("dt", dt)
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.integrator, self.substeps, self.dt = integrator, substeps, dt
        self.height = checks.finite_number("height", height)
        self.start, self.wrap_angles = start, bool(wrap_angles)
        self.observe, self.angle_convention = observe, angle_convention
        self.m1 = self.m2 = self.l1 = 1.0
        self.lc1 = self.lc2 = 0.5
        self.inertia = 1.0
        self.max_velocity = (4 * math.pi, 9 * math.pi)
        super().__init__(num_envs, max_steps=max_steps, **kwargs)

    @property
    def observation(self) -> torch.Tensor:
        if self.observe == "full":
            return self.full_state
        theta1, theta2 = self.full_state[:, 0], self.full_state[:, 1]
        if self.angle_convention == "thesis":
            return torch.stack([theta1 + math.pi, theta1 + theta2 + math.pi], -1)
        return self.full_state[:, :2]

    def tip_height(self, state: torch.Tensor | None = None) -> torch.Tensor:
        s = self.full_state if state is None else state
        return -torch.cos(s[:, 0]) - torch.cos(s[:, 0] + s[:, 1])

    def energy(self, state: torch.Tensor | None = None) -> torch.Tensor:
        """Total mechanical energy (kinetic + potential, pivot at height 0), (B,)."""
        s = self.full_state if state is None else state
        t1, t2, w1, w2 = s.unbind(-1)
        m1, m2, l1, lc1, lc2, inertia = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.inertia
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * torch.cos(t2)) + 2 * inertia
        d2 = m2 * (lc2**2 + l1 * lc2 * torch.cos(t2)) + inertia
        d22 = m2 * lc2**2 + inertia
        kinetic = 0.5 * (d1 * w1**2 + 2 * d2 * w1 * w2 + d22 * w2**2)
        potential = -self.gravity * (
            (m1 * lc1 + m2 * l1) * torch.cos(t1) + m2 * lc2 * torch.cos(t1 + t2)
        )
        return kinetic + potential

    def _initial_state(self, mask):
        if self.start == "rest":
            return torch.zeros(self.num_envs, 4, dtype=self.dtype, device=self.device)
        draws = [self.rng.uniform(mask, self.dtype) for _ in range(4)]
        return torch.stack(draws, -1) * 0.2 - 0.1

    def derivatives(self, s: torch.Tensor, torque: torch.Tensor) -> torch.Tensor:
        """ds/dt for states (B, 4) and torques (B,), Sutton & Barto's equations."""
        t1, t2, w1, w2 = s.unbind(-1)
        a1, a2 = self.accelerations(t1, t2, w1, w2, torque)
        return torch.stack([w1, w2, a1, a2], -1)

    def accelerations(self, t1, t2, w1, w2, torque) -> tuple[torch.Tensor, torch.Tensor]:
        r"""(θ̈₁, θ̈₂), each (B,), for angles, velocities and torques (B,) (Sutton & Barto):

        .. math::
            d_1 = m_1 l_{c1}^2 + m_2 (l_1^2 + l_{c2}^2 + 2 l_1 l_{c2} \cos θ_2) + I_1 + I_2,
            \quad d_2 = m_2 (l_{c2}^2 + l_1 l_{c2} \cos θ_2) + I_2,

            φ_2 = m_2 l_{c2} g \cos(θ_1 + θ_2 − π/2), \quad
            φ_1 = −m_2 l_1 l_{c2} \sin θ_2\,(θ̇_2^2 + 2 θ̇_2 θ̇_1)
                  + (m_1 l_{c1} + m_2 l_1) g \cos(θ_1 − π/2) + φ_2,

            θ̈_2 = \frac{τ + (d_2/d_1) φ_1 − m_2 l_1 l_{c2} θ̇_1^2 \sin θ_2 − φ_2}
                        {m_2 l_{c2}^2 + I_2 − d_2^2/d_1}, \quad
            θ̈_1 = −(d_2 θ̈_2 + φ_1)/d_1.

        Written as few tensor operations as the equations allow (most in place): at the batch
        sizes of a trial population, each operation costs microseconds of dispatch, not
        arithmetic.
        """
        m1, m2, l1, lc1, lc2, inertia = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.inertia
        g = self.gravity
        coupling = m2 * l1 * lc2
        cos2, sin2 = torch.cos(t2), torch.sin(t2)
        d1 = cos2.mul(2 * coupling).add_(m1 * lc1**2 + m2 * (l1**2 + lc2**2) + 2 * inertia)
        d2 = cos2.mul_(coupling).add_(m2 * lc2**2 + inertia)  # cos2 is not needed again
        phi2 = torch.add(t1, t2).sub_(math.pi / 2).cos_().mul_(m2 * lc2 * g)
        phi1 = (
            torch.sub(t1, math.pi / 2)
            .cos_()
            .mul_((m1 * lc1 + m2 * l1) * g)
            .add_(phi2)
            .sub_(torch.add(w2, w1, alpha=2).mul_(w2).mul_(sin2), alpha=coupling)
        )
        ratio = d2 / d1
        numerator = (
            torch.addcmul(torque, ratio, phi1)
            .sub_(torch.mul(w1, w1).mul_(sin2), alpha=coupling)
            .sub_(phi2)
        )
        a2 = numerator.div_(ratio.mul_(d2).neg_().add_(m2 * lc2**2 + inertia))
        a1 = torch.addcmul(phi1, d2, a2).div_(d1).neg_()
        return a1, a2

    def advance(self, s, torque):
        if self.integrator == "rk4":  # Gymnasium's rk4(_dsdt, s, [0, dt])
            h = self.dt
            k1 = self.derivatives(s, torque)
            k2 = self.derivatives(s + h / 2.0 * k1, torque)
            k3 = self.derivatives(s + h / 2.0 * k2, torque)
            k4 = self.derivatives(s + h * k3, torque)
            s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            t1, t2, w1, w2 = s.unbind(-1)
            w1, w2 = self._bound(w1, w2)
        else:
            h = self.dt / self.substeps
            t1, t2, w1, w2 = s.unbind(-1)
            for _ in range(self.substeps):
                a1, a2 = self.accelerations(t1, t2, w1, w2, torque)
                if self.integrator == "explicit":  # the angles move with the old velocities
                    t1, t2 = torch.add(t1, w1, alpha=h), torch.add(t2, w2, alpha=h)
                w1, w2 = self._bound(torch.add(w1, a1, alpha=h), torch.add(w2, a2, alpha=h))
                if self.integrator == "semi-implicit":  # velocities first, then the angles
                    t1, t2 = torch.add(t1, w1, alpha=h), torch.add(t2, w2, alpha=h)
        if self.wrap_angles:
            t1, t2 = _wrap(t1), _wrap(t2)
        return torch.stack([t1, t2, w1, w2], -1)

    def _bound(self, w1, w2):
        return (
            w1.clamp(-self.max_velocity[0], self.max_velocity[0]),
            w2.clamp(-self.max_velocity[1], self.max_velocity[1]),
        )

    def render(self, index: int = 0):
        from .render import acrobot

        theta1, theta2 = (float(a) for a in self.full_state[index, :2])
        return acrobot(theta1, theta2, self.height)

    def at_goal(self, state):
        return self.tip_height(state) > self.height


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    """Onto [−π, π), as Gymnasium's ``wrap(x, -pi, pi)``."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi
