import pytest
import torch

from timeseries.tasks import narma
from timeseries.tuning import NarmaNRMSE
from torch_esn import Readout, Reservoir
from torch_esn.tune import Hyperparameters, readout_loss

SETTINGS = [
    dict(spectral_radius=0.9, leak_rate=0.6, input_scale=0.5, input_bias=0.3, ridge=1e-6),
    dict(spectral_radius=0.7, leak_rate=1.0, input_scale=1.5, input_bias=0.0, ridge=1e-9),
]


def data(steps=1601):
    u, y = narma(steps, 10, seed=0)
    return u[:, :-1], y[:, 1:]  # the state after u(t) reads y(t + 1)


def test_narma_objective_is_the_tuned_readout_loss_on_the_same_draws():
    """TPE's score and the gradient's loss are the same error per instance: the objective's
    validation errors equal torch_esn.tune.readout_loss's for the same settings and seeds
    (the loss averages the NMSE over seeds, the score the log10 NRMSE)."""
    u, y = data()
    objective = NarmaNRMSE(size=40, seeds=(0, 1), inputs=u, targets=y, train=1000, washout=100)
    truth = y[:, 1000:].double()
    nmse = ((objective.predictions(SETTINGS) - truth).square().mean((1, 2)) / truth.var()).view(
        2, 2
    )
    reservoir = Reservoir(
        1, 40, input_bias=1.0, density=0.25, instances=4, seed=[0, 1, 0, 1], dtype=torch.float64
    )
    with torch.no_grad():
        loss = readout_loss(
            reservoir,
            Hyperparameters.from_settings(SETTINGS),
            (u[0, :1000], y[0, :1000]),
            (u[0, 1000:], y[0, 1000:]),
            washout=100,
        )
    torch.testing.assert_close(nmse.mean(1), loss, rtol=1e-8, atol=0)
    scores = objective(SETTINGS)
    torch.testing.assert_close(
        torch.tensor(scores, dtype=torch.float64), (0.5 * nmse.log10()).mean(1), rtol=1e-12, atol=0
    )


def test_narma_objective_one_setting_equals_a_readout_fitted_by_hand():
    u, y = data()
    objective = NarmaNRMSE(size=30, seeds=(3,), inputs=u, targets=y, train=1000, washout=100)
    setting = SETTINGS[0]
    reservoir = Reservoir(
        1,
        30,
        spectral_radius=setting["spectral_radius"],
        leak_rate=setting["leak_rate"],
        input_scale=setting["input_scale"],
        input_bias=setting["input_bias"],
        density=min(1.0, 10 / 30),
        seed=3,
        dtype=torch.float64,
    )
    with torch.no_grad():
        x, _ = reservoir(u.double())
    z = torch.cat([u.double(), x], -1)
    readout = Readout(31, 1, dtype=torch.float64).fit(
        z[:, 100:1000], y[:, 100:1000].double(), ridge=setting["ridge"]
    )
    with torch.no_grad():
        error = (readout(z[:, 1000:]) - y[:, 1000:]).square().mean()
    expected = torch.log10((error / y[:, 1000:].double().var()).sqrt())
    assert objective([setting])[0] == pytest.approx(float(expected), rel=1e-9)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(train=1600), "washout < train"),
        (dict(washout=1000), "washout < train"),
        (dict(inputs=None), "inputs must be a tensor"),
    ],
)
def test_narma_objective_refuses_lengths_it_cannot_score(change, match):
    u, y = data()
    arguments = dict(size=10, inputs=u, targets=y, train=1000, washout=100) | change
    with pytest.raises(ValueError, match=match):
        NarmaNRMSE(**arguments)
