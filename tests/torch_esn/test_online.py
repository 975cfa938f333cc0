import math

import pytest
import torch

from torch_esn import ESN, LMSReadout, Readout, Reservoir, RLSReadout


def design(rows=300, features=6, outputs=2, seed=0, instances=1):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(instances, rows, features, generator=g, dtype=torch.float64)
    w = torch.randn(instances, features, outputs, generator=g, dtype=torch.float64)
    y = z @ w + 0.3 + 0.05 * torch.randn(instances, rows, outputs, generator=g, dtype=torch.float64)
    return z, y


@pytest.mark.parametrize("k", [1, 3])  # one row per instance per step, or three
def test_rls_equals_the_batch_ridge_solution(k):
    E, alpha = 2, 0.5
    z, y = design(rows=240, instances=E * k)  # B = k·E sequences
    rls = RLSReadout(6, 2, instances=E, alpha=alpha, dtype=torch.float64).fit(z, y)
    ridge = Readout(6, 2, instances=E, ridge=alpha, regularize_bias=True, dtype=torch.float64)
    ridge.fit(z, y)
    expected = ridge.coefficients().detach()
    relative = (rls.coefficients() - expected).abs().max() / expected.abs().max()
    assert relative < 1e-8
    # and from any point on: the same as the ridge fit of all rows so far
    more_z, more_y = design(rows=50, instances=E * k, seed=1)
    rls.fit(more_z, more_y)
    ridge.fit(torch.cat([z, more_z], 1), torch.cat([y, more_y], 1))
    expected = ridge.coefficients().detach()
    assert (rls.coefficients() - expected).abs().max() / expected.abs().max() < 1e-8


def test_forgetting_weights_old_rows_less():
    # a target that changes halfway: with forgetting the readout follows the new one
    z, _ = design(rows=400, features=1, outputs=1)
    y = torch.where(torch.arange(400).view(1, -1, 1) < 200, 2.0 * z, -1.0 * z)
    remembering = RLSReadout(1, 1, bias=False, dtype=torch.float64).fit(z, y)
    forgetting = RLSReadout(1, 1, bias=False, forgetting=0.95, dtype=torch.float64).fit(z, y)
    assert abs(float(forgetting.weight.detach()) + 1.0) < 1e-3  # the new slope (old rows: 0.95^200)
    assert abs(float(remembering.weight.detach()) - 0.5) < 0.2  # the average of both


def test_lms_converges_on_a_linear_target():
    z, _ = design(rows=3000, features=4, outputs=1)
    w = torch.tensor([[0.5], [-1.0], [2.0], [0.1]], dtype=torch.float64)
    y = z @ w - 0.7
    lms = LMSReadout(4, 1, rate=0.5, dtype=torch.float64).fit(z, y)
    torch.testing.assert_close(lms.weight[0].mT, w, atol=1e-6, rtol=0)
    torch.testing.assert_close(
        lms.bias[0], torch.tensor([-0.7], dtype=torch.float64), atol=1e-6, rtol=0
    )


def test_force_learns_a_periodic_target_in_closed_loop():
    # Sussillo & Abbott 2009: RLS on the fed-back output while the loop runs on its own
    t = torch.arange(4000, dtype=torch.float64)
    target = (0.6 * torch.sin(2 * math.pi * t / 60) + 0.3 * torch.sin(2 * math.pi * t / 30)).view(
        1, -1, 1
    )
    reservoir = Reservoir(
        1,
        200,
        spectral_radius=1.0,
        density=0.1,
        leak_rate=0.3,
        input_scale=1.0,
        seed=0,
        dtype=torch.float64,
    )
    readout = RLSReadout(201, 1, alpha=1.0, dtype=torch.float64)
    esn = ESN(reservoir, 1, readout=readout)
    start = esn.warm_up(target[:, :1])
    untrained, _ = esn.run(start, 500)  # the zero readout: nothing like the target
    assert (untrained - target[:, 1:501]).abs().max() > 0.5
    _, state = esn.run(start, 3000, targets=target[:, 1:3001])
    free, _ = esn.run(state, 500)  # no more learning
    error = (free - target[:, 3001:3501]).abs().max()
    assert error < 0.05, error


def test_online_readouts_refuse_what_they_cannot_do():
    rls = RLSReadout(3, 1, dtype=torch.float64)
    z, y = torch.zeros(5, 3, dtype=torch.float64), torch.zeros(5, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match="sample_weight"):
        rls.fit(z, y, sample_weight=torch.ones(5, dtype=torch.float64))
    with pytest.raises(ValueError, match="alpha must be positive"):
        RLSReadout(3, 1, alpha=0.0)
    with pytest.raises(ValueError, match="forgetting"):
        RLSReadout(3, 1, forgetting=1.5)
    esn = ESN(Reservoir(1, 10, density=0.5, seed=0, dtype=torch.float64), 1)
    with pytest.raises(TypeError, match="online readout"):
        state = esn.warm_up(torch.zeros(1, 5, 1, dtype=torch.float64))
        esn.run(state, 3, targets=torch.zeros(1, 3, 1, dtype=torch.float64))


def test_rls_with_forgetting_and_an_unexcited_feature_stays_finite():
    """A feature that is always 0 with forgetting 0.9: unbounded, P grows as 0.9^(−t) until
    every weight is NaN (step ~6700); bounded, it warns once and the fit of the excited
    features is the one without the dead feature."""
    g = torch.Generator().manual_seed(0)
    z = torch.randn(8000, 3, generator=g, dtype=torch.float64)
    z[:, 2] = 0.0
    y = z[:, :2] @ torch.tensor([[1.5], [-0.5]], dtype=torch.float64) + 0.25
    rls = RLSReadout(3, 1, forgetting=0.9, dtype=torch.float64)
    with pytest.warns(RuntimeWarning, match="not excited"):
        for t in range(len(z)):
            rls.update(z[t : t + 1], y[t : t + 1])
    assert torch.isfinite(rls.P).all() and torch.isfinite(rls.weight).all()
    torch.testing.assert_close(rls.weight[0, 0, :2], torch.tensor([1.5, -0.5], dtype=torch.float64))
    torch.testing.assert_close(rls.bias[0, 0], torch.tensor(0.25, dtype=torch.float64))


def test_rls_refuses_an_alpha_whose_initial_p_is_not_finite():
    with pytest.raises(ValueError, match="alpha must give a finite P₀"):
        RLSReadout(3, 1, alpha=1e-320)
    with pytest.raises(ValueError, match="max_gain must be a number >= 1 or None"):
        RLSReadout(3, 1, max_gain=0.5)
