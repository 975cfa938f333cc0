import re

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from timeseries import henon, logistic, lorenz, lorenz96, lorenz_fixed_points, mackey_glass, rossler


def test_lorenz_equilibria_stay_put():
    points = lorenz_fixed_points()
    run = lorenz(1000, initial=points, transient=0)
    assert torch.equal(run[0], torch.zeros(1000, 3, dtype=torch.float64))  # the origin
    assert float((run[1:] - points[1:, None]).abs().max()) < 1e-9  # C+ and C-


def test_lorenz_matches_a_high_accuracy_reference_to_fourth_order():
    start = np.array([1.0, 1.0, 20.0])

    def f(_, s):
        return [10 * (s[1] - s[0]), s[0] * (28 - s[2]) - s[1], s[0] * s[1] - 8 / 3 * s[2]]

    t = np.arange(201) * 0.01
    ref = solve_ivp(f, (0, 2.0), start, method="DOP853", t_eval=t, rtol=1e-13, atol=1e-13).y.T
    initial = torch.from_numpy(start).view(1, 3)
    coarse = lorenz(201, 0.01, initial=initial, transient=0)[0].numpy()
    fine = lorenz(401, 0.005, initial=initial, transient=0)[0, ::2].numpy()
    error_coarse, error_fine = np.abs(coarse - ref).max(), np.abs(fine - ref).max()
    assert error_coarse < 1e-3  # two time units of RK4 at dt = 0.01
    # fourth order: halving dt divides the error by 2^4 = 16 asymptotically (≈ 25–34 here,
    # still pre-asymptotic); a third-order method would give ≈ 8
    assert 12 < error_coarse / error_fine < 40


def test_lorenz_is_batched_and_seeded():
    a, b = lorenz(50, batch=3, seed=1), lorenz(50, batch=3, seed=1)
    assert a.shape == (3, 50, 3) and torch.equal(a, b)
    single = lorenz(50, initial=a[1, :1], transient=0)
    torch.testing.assert_close(single[0], a[1], rtol=0, atol=1e-12)


class MethodOfSteps:
    """An independent reference for the delay equation: scipy's DOP853 interval by interval
    (length τ), the delayed term of each interval read from the dense solution of the one
    before (the constant history x0 before t = 0)."""

    def __init__(self, tau, t_end, x0=1.2):
        self.tau, self.x0, self.pieces = tau, x0, []
        start, x_start = 0.0, x0
        while start < t_end:
            end = min(start + tau, t_end)
            sol = solve_ivp(
                self._rhs,
                (start, end),
                [x_start],
                method="DOP853",
                dense_output=True,
                rtol=1e-11,
                atol=1e-12,
            )
            self.pieces.append((start, end, sol))
            start, x_start = end, float(sol.y[0, -1])

    def __call__(self, t):
        if t <= 0:
            return self.x0
        for start, end, sol in self.pieces:
            if start <= t <= end:
                return float(sol.sol(t)[0])
        raise ValueError(t)

    def _rhs(self, t, x):
        d = self(t - self.tau)
        return [0.2 * d / (1 + d**10) - 0.1 * x[0]]


def test_mackey_glass_matches_method_of_steps_reference():
    reference = MethodOfSteps(17.0, 170.0)
    ours = mackey_glass(1700, tau=17.0, dt=0.1)[0, :, 0].numpy()  # x(0.1), …, x(170)
    times = 0.1 * np.arange(1, 1701)
    expected = np.array([reference(t) for t in times])
    assert np.abs(ours - expected).max() < 1e-4


def test_mackey_glass_range_and_quasi_period_for_tau_17():
    x = mackey_glass(3000, subsample=10, transient=300)[0, :, 0].numpy()  # 1.0 time unit apart
    assert 0.35 < x.min() < 0.5 and 1.2 < x.max() < 1.4
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    frequencies = np.fft.rfftfreq(len(x), 1.0)
    period = 1 / frequencies[1 + np.argmax(power[1:])]
    assert 45 <= period <= 55  # the well-known quasi-period of about 50 time units


def test_mackey_glass_batched_initial_histories():
    runs = mackey_glass(100, initial=torch.tensor([0.9, 1.2], dtype=torch.float64), subsample=5)
    single = mackey_glass(100, initial=0.9, subsample=5)
    assert runs.shape == (2, 100, 1)
    torch.testing.assert_close(runs[0], single[0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="whole number"):
        mackey_glass(10, tau=17.05)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: mackey_glass(200, tau=0.0), "tau must be positive, got 0.0"),
        (lambda: mackey_glass(200, tau=-17.0), "tau must be positive"),
        (lambda: mackey_glass(20, transient=-5), "transient must be a non-negative integer"),
        (lambda: mackey_glass(20, dt=0.0), "dt must be positive"),
        (lambda: lorenz(20, transient=-5), "transient must be a non-negative integer"),
        (lambda: lorenz(20, dt=float("nan")), "dt must be a finite number"),
        (lambda: rossler(20, transient=-1), "transient must be a non-negative integer"),
        (lambda: lorenz96(20, dt=-0.01), "dt must be positive"),
        (lambda: henon(20, transient=-5), "transient must be a non-negative integer"),
        (lambda: logistic(20, transient=-5), "transient must be a non-negative integer"),
    ],
)
def test_generators_refuse_a_delay_step_or_transient_that_cannot_be(make, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make()
