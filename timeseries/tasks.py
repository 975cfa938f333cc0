r"""Standard benchmark series for reservoir computing: input-driven NARMA tasks, the Hénon
and logistic maps, and multiple superimposed oscillators.

Every generator returns float64 tensors of shape (B, T, F) and is seeded. NARMA returns the
input series and its target.
"""

from __future__ import annotations

import numpy as np
import torch

from torch_esn import checks

from .systems import _generator, _positive_int


def narma(
    n_steps: int, order: int = 10, *, batch: int = 1, seed: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""NARMA of order n (Atiya & Parlos 2000) driven by u(t) ~ U[0, 0.5]:

    .. math:: y(t+1) = 0.3\,y(t) + 0.05\,y(t)\sum_{i=0}^{n-1} y(t-i)
              + 1.5\,u(t-n+1)\,u(t) + 0.1

    for n = 10; for n ≥ 20 the usual form takes tanh of the right-hand side and the
    coefficients (0.2, 0.004, 1.5, 0.001) (e.g. NARMA-30), which keeps it bounded.

    Returns:
        ``(u, y)``, each (B, T, 1): the input and the target series (y(0…n−1) = 0).
    """
    _positive_int("n_steps", n_steps)
    _positive_int("order", order)
    u = 0.5 * torch.rand(batch, n_steps, generator=_generator(seed), dtype=torch.float64)
    un = u.numpy()
    y = np.zeros((batch, n_steps))
    a, b, c, d = (0.3, 0.05, 1.5, 0.1) if order < 20 else (0.2, 0.004, 1.5, 0.001)
    for t in range(order - 1, n_steps - 1):  # NumPy: ~10^4 tiny sequential steps
        window = y[:, t - order + 1 : t + 1].sum(-1)
        value = a * y[:, t] + b * y[:, t] * window + c * un[:, t - order + 1] * un[:, t] + d
        y[:, t + 1] = value if order < 20 else np.tanh(value)
    return u.unsqueeze(-1), torch.from_numpy(y).unsqueeze(-1)


def henon(
    n_steps: int,
    *,
    a: float = 1.4,
    b: float = 0.3,
    initial: torch.Tensor | None = None,
    batch: int = 1,
    transient: int = 100,
    seed: int | None = None,
) -> torch.Tensor:
    """The Hénon map x' = 1 − a x² + y, y' = b x (a = 1.4, b = 0.3); (B, T, 2) float64.
    Random initial points are U[−0.1, 0.1]² from ``seed``."""
    _positive_int("n_steps", n_steps)
    checks.non_negative_int("transient", transient)
    if initial is None:
        initial = 0.2 * torch.rand(batch, 2, generator=_generator(seed), dtype=torch.float64) - 0.1
    state = torch.as_tensor(initial, dtype=torch.float64).reshape(-1, 2).numpy().copy()
    out = np.empty((state.shape[0], n_steps, 2))
    for t in range(transient + n_steps):
        if t >= transient:
            out[:, t - transient] = state
        x, y = state[:, 0], state[:, 1]
        state = np.stack([1 - a * x * x + y, b * x], -1)
    return torch.from_numpy(out)


def logistic(
    n_steps: int,
    *,
    r: float = 3.9,
    initial: torch.Tensor | float | None = None,
    batch: int = 1,
    transient: int = 100,
    seed: int | None = None,
) -> torch.Tensor:
    """The logistic map x' = r x (1 − x) (r = 3.9: chaotic); (B, T, 1) float64. Random
    initial values are U[0.1, 0.9] from ``seed``."""
    _positive_int("n_steps", n_steps)
    checks.non_negative_int("transient", transient)
    if initial is None:
        initial = 0.1 + 0.8 * torch.rand(batch, generator=_generator(seed), dtype=torch.float64)
    x = torch.as_tensor(initial, dtype=torch.float64).reshape(-1).numpy().copy()
    out = np.empty((x.shape[0], n_steps))
    for t in range(transient + n_steps):
        if t >= transient:
            out[:, t - transient] = x
        x = r * x * (1 - x)
    return torch.from_numpy(out).unsqueeze(-1)


# The frequencies of Jaeger's multiple superimposed oscillators (MSO1 … MSO8), 0.2, 0.311, …
MSO_FREQUENCIES = (0.2, 0.311, 0.42, 0.51, 0.63, 0.74, 0.85, 0.97)


def mso(n_steps: int, oscillators: int = 2, *, batch: int = 1) -> torch.Tensor:
    r"""Multiple superimposed oscillators, :math:`s(t) = \sum_{i=1}^{n} \sin(\alpha_i t)`
    with the first n of ``MSO_FREQUENCIES`` (MSO-n), t = 0, 1, 2, …; (B, T, 1) float64."""
    _positive_int("n_steps", n_steps)
    if not 1 <= oscillators <= len(MSO_FREQUENCIES):
        raise ValueError(f"oscillators must lie in 1 … {len(MSO_FREQUENCIES)}, got {oscillators}")
    t = torch.arange(n_steps, dtype=torch.float64)
    s = sum(torch.sin(f * t) for f in MSO_FREQUENCIES[:oscillators])
    return s.view(1, -1, 1).expand(batch, -1, -1).clone()
