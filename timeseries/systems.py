"""Chaotic benchmark systems (thesis ch. 7.2), integrated by RK4, batched.

Both generators return float64 tensors of shape (B, n_steps, F), one trajectory per
initial condition, and take ``seed`` for random initial conditions.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from torch_esn import checks

LORENZ_LYAPUNOV = 0.9056  # largest Lyapunov exponent of the classic Lorenz system


def _generator(seed: int | None) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(int(torch.randint(0, 2**62, ())) if seed is None else seed)
    return g


def _positive_int(name, value):
    return checks.positive_int(name, value)


def _steps(n_steps, dt, transient) -> tuple[int, float, int]:
    """A generator's length, step and transient, checked: T ≥ 1 samples, Δt > 0, and a
    transient of zero or more steps (a negative one would return fewer samples)."""
    n_steps = checks.positive_int("n_steps", n_steps)
    dt = checks.finite_number("dt", dt)
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    return n_steps, dt, checks.non_negative_int("transient", transient)


def lorenz_derivative(state: torch.Tensor, sigma: float, rho: float, beta: float) -> torch.Tensor:
    x, y, z = state.unbind(-1)
    return torch.stack([sigma * (y - x), x * (rho - z) - y, x * y - beta * z], -1)


def lorenz(
    n_steps: int,
    dt: float = 0.01,
    *,
    initial: torch.Tensor | None = None,
    batch: int = 1,
    transient: int = 1000,
    sigma: float = 10.0,
    rho: float = 28.0,
    beta: float = 8.0 / 3.0,
    seed: int | None = None,
) -> torch.Tensor:
    r"""The Lorenz system :math:`\dot x = \sigma(y-x),\ \dot y = x(\rho-z)-y,\ \dot z = xy-\beta z`
    by classical RK4 with step ``dt``.

    Args:
        n_steps: T, samples returned (after ``transient`` discarded steps).
        initial: (B, 3) initial states; default ``batch`` random states near the attractor
            (U[−10, 10]² × U[10, 40], from ``seed``).
        transient: steps integrated and dropped first, to land on the attractor.

    Returns:
        (B, T, 3) float64; element 0 of the time axis is the state after the transient.
    """
    _positive_int("n_steps", n_steps)
    if initial is None:
        g = _generator(seed)
        low = torch.tensor([-10.0, -10.0, 10.0], dtype=torch.float64)
        span = torch.tensor([20.0, 20.0, 30.0], dtype=torch.float64)
        initial = low + span * torch.rand(batch, 3, generator=g, dtype=torch.float64)
    state = torch.as_tensor(initial, dtype=torch.float64).reshape(-1, 3).clone()
    return rk4(lambda s: lorenz_derivative(s, sigma, rho, beta), state, dt, n_steps, transient)


def rk4(f, state: torch.Tensor, dt: float, n_steps: int, transient: int = 0) -> torch.Tensor:
    """Classical RK4 of ds/dt = f(s) from ``state`` (B, F): (B, n_steps, F) float64, the
    first sample the state after ``transient`` steps."""
    n_steps, dt, transient = _steps(n_steps, dt, transient)
    out = torch.empty(state.shape[0], n_steps, state.shape[-1], dtype=torch.float64)
    for t in range(transient + n_steps):
        if t >= transient:
            out[:, t - transient] = state
        k1 = f(state)
        k2 = f(state + dt / 2 * k1)
        k3 = f(state + dt / 2 * k2)
        k4 = f(state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def rossler_derivative(state: torch.Tensor, a: float, b: float, c: float) -> torch.Tensor:
    x, y, z = state.unbind(-1)
    return torch.stack([-y - z, x + a * y, b + z * (x - c)], -1)


def rossler(
    n_steps: int,
    dt: float = 0.05,
    *,
    initial: torch.Tensor | None = None,
    batch: int = 1,
    transient: int = 2000,
    a: float = 0.2,
    b: float = 0.2,
    c: float = 5.7,
    seed: int | None = None,
) -> torch.Tensor:
    r"""The Rössler system :math:`\dot x = -y - z,\ \dot y = x + a y,\ \dot z = b + z(x - c)`
    (a = b = 0.2, c = 5.7: the chaotic band) by RK4 with step ``dt``; (B, T, 3) float64.
    Random initial states are U[−5, 5]² × U[0, 1] from ``seed``."""
    _positive_int("n_steps", n_steps)
    if initial is None:
        g = _generator(seed)
        low = torch.tensor([-5.0, -5.0, 0.0], dtype=torch.float64)
        span = torch.tensor([10.0, 10.0, 1.0], dtype=torch.float64)
        initial = low + span * torch.rand(batch, 3, generator=g, dtype=torch.float64)
    state = torch.as_tensor(initial, dtype=torch.float64).reshape(-1, 3).clone()
    return rk4(lambda s: rossler_derivative(s, a, b, c), state, dt, n_steps, transient)


def lorenz96_derivative(state: torch.Tensor, forcing: float) -> torch.Tensor:
    """dx_i/dt = (x_{i+1} − x_{i−2}) x_{i−1} − x_i + F, indices cyclic."""
    return (state.roll(-1, -1) - state.roll(2, -1)) * state.roll(1, -1) - state + forcing


def lorenz96(
    n_steps: int,
    dt: float = 0.01,
    *,
    dimension: int = 40,
    forcing: float = 8.0,
    initial: torch.Tensor | None = None,
    batch: int = 1,
    transient: int = 1000,
    seed: int | None = None,
) -> torch.Tensor:
    """Lorenz-96 (Lorenz 1996) with ``dimension`` sites and forcing F (8: chaotic) by RK4;
    (B, T, dimension) float64. Random initial states are F plus U[−0.5, 0.5] noise."""
    _positive_int("n_steps", n_steps)
    _positive_int("dimension", dimension)
    if dimension < 4:
        raise ValueError(f"dimension must be at least 4, got {dimension}")
    if initial is None:
        noise = torch.rand(batch, dimension, generator=_generator(seed), dtype=torch.float64)
        initial = forcing + noise - 0.5
    state = torch.as_tensor(initial, dtype=torch.float64).reshape(-1, dimension).clone()
    return rk4(lambda s: lorenz96_derivative(s, forcing), state, dt, n_steps, transient)


def mackey_glass(
    n_steps: int,
    tau: float = 17.0,
    dt: float = 0.1,
    *,
    subsample: int = 1,
    initial: float | torch.Tensor | None = 1.2,
    batch: int = 1,
    transient: int = 0,
    alpha: float = 0.2,
    beta: float = 10.0,
    gamma: float = 0.1,
    seed: int | None = None,
) -> torch.Tensor:
    r"""The Mackey-Glass delay equation
    :math:`\dot x = \alpha\,x(t-\tau)/(1 + x(t-\tau)^\beta) - \gamma x(t)` by RK4.

    The delayed term comes from the stored history (τ / dt must be a whole number of
    steps); at the half steps RK4 needs, it is the linear interpolation of the two stored
    neighbours.

    Args:
        n_steps: T, samples returned.
        subsample: keep every ``subsample``-th integration step (Jaeger's setting samples
            every 1.0 time unit: ``dt=0.1, subsample=10``).
        initial: the constant history x(t ≤ 0): a number, a (B,) tensor, or ``None`` for
            ``batch`` random values U[0.5, 1.5] from ``seed``.
        transient: samples (after subsampling) integrated and dropped first.

    Returns:
        (B, T, 1) float64.
    """
    n_steps, dt, transient = _steps(n_steps, dt, transient)
    _positive_int("subsample", subsample)
    tau = checks.finite_number("tau", tau)
    if tau <= 0:  # the history would be read before it is written
        raise ValueError(f"tau must be positive, got {tau!r}")
    delay = round(tau / dt)
    if abs(delay * dt - tau) > 1e-9 * tau:
        raise ValueError(f"tau / dt must be a whole number of steps, got {tau} / {dt}")
    if initial is None:
        initial = 0.5 + torch.rand(batch, generator=_generator(seed), dtype=torch.float64)
    x0 = torch.as_tensor(initial, dtype=torch.float64).reshape(-1)
    if x0.numel() == 1:
        x0 = x0.expand(batch)
    total = (transient + n_steps) * subsample
    # NumPy, not torch: this loop is ~10^5 tiny sequential steps, where torch's per-operator
    # overhead would dominate. history[:, i] is x at step i − delay; the first delay + 1
    # entries hold the constant initial history.
    history = np.empty((x0.numel(), delay + 1 + total))
    history[:, : delay + 1] = x0.numpy()[:, None]

    def f(x, delayed):
        return alpha * delayed / (1 + delayed**beta) - gamma * x

    for n in range(total):
        i = n + delay  # index of x(t_n)
        x = history[:, i]
        lag_now, lag_next = history[:, i - delay], history[:, i - delay + 1]
        lag_half = 0.5 * (lag_now + lag_next)
        k1 = f(x, lag_now)
        k2 = f(x + dt / 2 * k1, lag_half)
        k3 = f(x + dt / 2 * k2, lag_half)
        k4 = f(x + dt * k3, lag_next)
        history[:, i + 1] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    series = history[:, delay + 1 :: subsample][:, transient : transient + n_steps]
    return torch.from_numpy(np.ascontiguousarray(series)).unsqueeze(-1)


def lorenz_fixed_points(rho: float = 28.0, beta: float = 8.0 / 3.0) -> torch.Tensor:
    """The three equilibria of the Lorenz system, (3, 3): the origin and C±."""
    r = math.sqrt(beta * (rho - 1))
    return torch.tensor([[0.0, 0.0, 0.0], [r, r, rho - 1], [-r, -r, rho - 1]], dtype=torch.float64)
