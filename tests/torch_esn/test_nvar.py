from itertools import combinations_with_replacement

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from torch_esn.nvar import NGRC, NVAR


def test_features_are_the_delays_and_their_unique_monomials():
    nvar = NVAR(2, delays=2, stride=3, degree=3)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, 10, 2, generator=g, dtype=torch.float64)
    features = nvar(x)
    t = 7  # by hand: O_lin = [x(t), x(t − 3)], then every monomial of degree 2 and 3
    linear = torch.cat([x[0, t], x[0, t - 3]])
    expected = [*linear.tolist()]
    for q in (2, 3):
        for combo in combinations_with_replacement(range(4), q):
            expected.append(float(torch.prod(linear[list(combo)])))
    torch.testing.assert_close(features[0, t], torch.tensor(expected, dtype=torch.float64))
    assert nvar.num_features() == 4 + 10 + 20  # 4 linear, C(5, 2) = 10, C(6, 3) = 20
    assert features[0, 1, 2:4].abs().sum() == 0  # before the start: zeros


def test_step_by_step_features_equal_the_sequence():
    nvar = NVAR(3, delays=3, stride=2, degree=2)
    x = torch.randn(2, 30, 3, dtype=torch.float64)
    whole = nvar(x)
    memory = nvar.start(x[:, :12])
    for t in range(12, 30):
        f, memory = nvar.step(x[:, t], memory)
        torch.testing.assert_close(f, whole[:, t], rtol=0, atol=0)


def gauthier_lorenz(time_units: float = 20.0) -> torch.Tensor:
    """Gauthier et al. 2021's Lorenz63 data: scipy's RK23 at its default tolerances from
    their initial condition, sampled every 0.025."""

    def flow(t, s):
        return [10 * (s[1] - s[0]), s[0] * (28 - s[2]) - s[1], s[0] * s[1] - 8 / 3 * s[2]]

    times = np.arange(round(time_units / 0.025)) * 0.025
    start = [17.67715816276679, 12.931379185960404, 43.91404334248268]
    solution = solve_ivp(flow, (0, times[-1]), start, t_eval=times, method="RK23")
    return torch.from_numpy(solution.y.T.copy()).unsqueeze(0)


def test_ngrc_reproduces_gauthier_et_al_lorenz_forecast():
    # warm-up 5 time units (200 steps), training 10 (400 steps), ridge 2.5e-6, the
    # increment x(t+1) − x(t) fitted; NRMSE over one Lyapunov time (44 steps)
    data = gauthier_lorenz()
    model = NGRC(NVAR(3, delays=2, stride=1, degree=2), ridge=2.5e-6).fit(data[:, :601], warmup=200)
    forecast = model.run(model.warm_up(data[:, :601]), 44)
    variance = data[0, 601:].var(0, unbiased=False).sum()
    nrmse = ((forecast[0] - data[0, 601:645]).square().sum(-1).mean() / variance).sqrt()
    assert float(nrmse) < 0.01  # theirs: a few 1e-3


def test_bad_arguments():
    with pytest.raises(ValueError, match="delays"):
        NVAR(2, delays=0)
    with pytest.raises(ValueError, match="more than warmup"):
        NGRC(NVAR(1)).fit(torch.zeros(1, 2, 1, dtype=torch.float64))


def test_ngrc_names_a_start_or_series_it_cannot_run():
    g = torch.Generator().manual_seed(0)
    series = torch.randn(1, 200, 2, generator=g, dtype=torch.float64)
    model = NGRC(NVAR(2, delays=2, degree=2), ridge=1e-6).fit(series)
    x, memory = model.warm_up(series)
    assert model.run((x, memory), 5).shape == (1, 5, 2)
    with pytest.raises(ValueError, match=r"start's x must have .*2"):
        model.run((x[:, :1], memory), 5)  # the wrong input size
    with pytest.raises(ValueError, match="start's memory must have shape"):
        model.run((x, memory[:, :0]), 5)
    with pytest.raises(ValueError, match=r"series has dtype torch\.float32"):
        NGRC(NVAR(2, delays=2, degree=2)).fit(series.float())  # refused at fit, as run would
