import math

import torch

from timeseries import (
    LORENZ_LYAPUNOV,
    ClosedLoopPredictor,
    disturbed_closed_loop,
    nrmse84,
    sweep,
    valid_time,
)
from torch_esn import ESN, Reservoir


def series(steps=1500):
    t = torch.arange(steps, dtype=torch.float64)
    return (0.5 * torch.sin(0.2 * t) + 0.3 * torch.sin(0.2 * math.sqrt(2) * t)).view(1, -1, 1)


def predictor(instances=1, seed=0, n=60):
    reservoir = Reservoir(
        1,
        n,
        leak_rate=0.5,
        input_scale=0.5,
        input_bias=0.2,
        instances=instances,
        seed=seed,
        dtype=torch.float64,
    )
    return ClosedLoopPredictor(ESN(reservoir, 1, ridge=1e-8), washout=100)


def test_zero_disturbance_gives_zero_variance_and_a_perfect_predictor_never_crosses():
    s = series()
    p = predictor(instances=2).fit(s[:, :1000])
    own, _ = p.rollout(300)  # the undisturbed closed loop is, by definition, perfect
    result = disturbed_closed_loop(p, own.view(2, 300, 1), disturbances=5, epsilon=0.0)
    assert torch.equal(result.variance, torch.zeros(2, dtype=torch.float64))
    assert result.steps.tolist() == [[300] * 5] * 2 and result.capped == 10


def test_disturbances_change_the_runs_and_the_threshold_is_respected():
    s = series()
    p = predictor().fit(s[:, :1000])
    truth = s[:, 1000:]
    result = disturbed_closed_loop(p, truth, disturbances=8, epsilon=0.05, threshold=1e-4)
    assert result.steps.shape == (1, 8)
    assert float(result.variance[0]) > 0
    # rerun one disturbance by hand: the error crosses exactly at the reported step
    g = torch.Generator().manual_seed(0)
    noise = (torch.rand(1, 8, 1, generator=g, dtype=torch.float64) * 2 - 1) * 0.05
    prediction, _ = p.rollout(500, noise)
    error = (prediction - truth[:, :500]).square().sum(-1)
    for r, steps in enumerate(result.steps[0].tolist()):
        assert bool((error[r, :steps] <= 1e-4).all()) and float(error[r, steps]) > 1e-4


def test_batched_rollouts_equal_one_at_a_time():
    s = series()
    p = predictor(instances=2).fit(s[:, :1000])
    noise = torch.randn(2, 3, 1, dtype=torch.float64) * 0.01
    batched, _ = p.rollout(100, noise)
    for e in range(2):
        single = predictor(instances=1, seed=e).fit(s[:, :1000])
        # the same readout (batched and single fits differ by rounding in the Gram matrix)
        single.esn.readout.set_coefficients(p.esn.readout.coefficients()[e : e + 1].detach())
        for r in range(3):
            one, _ = single.rollout(100, noise[e : e + 1, r : r + 1])
            torch.testing.assert_close(batched[e * 3 + r], one[0], rtol=0, atol=1e-10)


def test_valid_time_on_synthetic_errors():
    truth = torch.sin(torch.linspace(0, 20, 1000, dtype=torch.float64)).view(1, 1000, 1)
    prediction = truth.clone()
    prediction[0, 250:] += 1.0
    vt = valid_time(prediction, truth, dt=0.01, lyapunov_exponent=LORENZ_LYAPUNOV)
    assert float(vt[0]) == 250 * 0.01 * LORENZ_LYAPUNOV


def test_nrmse84_is_small_on_an_easy_series_and_batched_over_instances():
    s = series(3000)
    reservoir = Reservoir(
        1,
        80,
        leak_rate=0.5,
        input_scale=0.5,
        input_bias=0.2,
        instances=2,
        seed=0,
        dtype=torch.float64,
    )
    esn = ESN(reservoir, 1, ridge=1e-10).fit(
        s[:, :999].expand(2, -1, -1), s[:, 1:1000].expand(2, -1, -1), washout=100
    )
    error = nrmse84(esn, s[:, 1000:], blocks=5, teacher=300, free=84, stride=100)
    assert error.shape == (2,) and float(error.max()) < 1e-3


def test_sweep_runs_the_grid_with_plain_and_mixture_readouts():
    s = series(1400)

    def make(n, seeds):
        return Reservoir(
            1,
            n,
            leak_rate=0.5,
            input_scale=0.5,
            input_bias=0.2,
            instances=seeds,
            seed=0,
            dtype=torch.float64,
        )

    cells = sweep(s[:, :1000], s[:, 1000:], [30, 60], [1, 2], make, seeds=2, disturbances=3)
    assert [(c.size, c.components) for c in cells] == [(30, 1), (30, 2), (60, 1), (60, 2)]
    assert all(c.result.steps.shape == (2, 3) for c in cells)


def test_a_closed_loop_that_diverges_is_a_failed_forecast_not_an_error():
    """Instance 1's readout is made ŷ = 10u + c: its forecast runs away to inf within a few
    hundred steps. Its T_closed is the step its error left the threshold; instance 0's is
    untouched; nothing raises though later chunks start from a non-finite state."""
    from timeseries.evaluation import steps_below_threshold

    s = series()
    p = predictor(instances=2).fit(s[:, :1000])
    truth = s[:, 1000:1500].expand(2, -1, -1)
    healthy = steps_below_threshold(p, p.equilibrium, truth, 0.01, chunk=50)
    with torch.no_grad():
        weight = p.esn.readout.weight
        weight[1] = 0.0
        weight[1, 0, 0] = 10.0  # the input column: the forecast grows tenfold a step
    prediction, _ = p.run(p.equilibrium, 500)
    assert not bool(torch.isfinite(prediction[1]).all())  # it does reach inf
    steps = steps_below_threshold(p, p.equilibrium, truth, 0.01, chunk=50)
    error = (prediction[1] - truth[1]).square().sum(-1)
    assert int(steps[1]) == int((~(error <= 0.01)).nonzero()[0, 0])
    assert int(steps[0]) == int(healthy[0])
