import numpy as np
import pytest
import torch
from sklearn.linear_model import Ridge

from torch_esn import Readout, RidgeStatistics


def design(rows=200, features=6, outputs=2, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(rows, features, generator=g, dtype=dtype)
    w = torch.randn(features, outputs, generator=g, dtype=dtype)
    y = z @ w + 0.3 + 0.05 * torch.randn(rows, outputs, generator=g, dtype=dtype)
    return z, y


def test_fit_equals_numpy_lstsq():
    z, y = design()
    readout = Readout(6, 2, dtype=torch.float64).fit(z, y)
    augmented = np.hstack([z.numpy(), np.ones((len(z), 1))])
    expected = np.linalg.lstsq(augmented, y.numpy(), rcond=None)[0]
    np.testing.assert_allclose(readout.coefficients()[0].detach().numpy(), expected, atol=1e-10)


def test_rank_deficient_design_gives_minimum_norm_solution():
    z, y = design(features=4)
    z = torch.cat([z, z[:, :2], z[:, :1] * 2.0], dim=1)  # three dependent columns
    readout = Readout(7, 2, dtype=torch.float64).fit(z, y)
    augmented = np.hstack([z.numpy(), np.ones((len(z), 1))])
    expected = np.linalg.lstsq(augmented, y.numpy(), rcond=None)[0]
    np.testing.assert_allclose(readout.coefficients()[0].detach().numpy(), expected, atol=1e-8)
    assert np.all(np.isfinite(readout.weight.detach().numpy()))


@pytest.mark.parametrize("ridge", [1e-3, 1.0, 50.0])
def test_ridge_equals_closed_form_and_sklearn(ridge):
    z, y = design()
    weights = torch.rand(200, dtype=torch.float64) + 0.5
    readout = Readout(6, 2, dtype=torch.float64).fit(z, y, ridge=ridge, sample_weight=weights)
    reference = Ridge(alpha=ridge, fit_intercept=True).fit(
        z.numpy(), y.numpy(), sample_weight=weights.numpy()
    )
    np.testing.assert_allclose(readout.weight[0].detach().numpy(), reference.coef_, atol=1e-9)
    np.testing.assert_allclose(readout.bias[0].detach().numpy(), reference.intercept_, atol=1e-9)

    # regularize_bias penalises the intercept too: (Z̃ᵀZ̃ + λI)⁻¹ Z̃ᵀY
    full = Readout(6, 2, ridge=ridge, regularize_bias=True, dtype=torch.float64).fit(z, y)
    zt = np.hstack([z.numpy(), np.ones((200, 1))])
    expected = np.linalg.solve(zt.T @ zt + ridge * np.eye(7), zt.T @ y.numpy())
    np.testing.assert_allclose(full.coefficients()[0].detach().numpy(), expected, atol=1e-9)


@pytest.mark.parametrize("ridge", [1e-3, 0.5])
def test_standardized_ridge_equals_sklearn_on_standardised_features(ridge):
    from sklearn.preprocessing import StandardScaler

    z, y = design()
    z = z * torch.tensor([1e-3, 0.1, 1.0, 10.0, 1e3, 1.0], dtype=torch.float64) + 5.0
    z = torch.cat([z, torch.full((200, 1), 0.2, dtype=torch.float64)], 1)  # a constant column
    weights = torch.rand(200, dtype=torch.float64) + 0.5
    readout = Readout(7, 2, dtype=torch.float64)
    readout.fit_statistics(readout.statistics(z, y, weights), ridge=ridge, standardize=True)

    scaler = StandardScaler().fit(z.numpy(), sample_weight=weights.numpy())
    n = float(weights.sum())  # λ is per unit of (weighted) mean squared error
    reference = Ridge(alpha=ridge * n).fit(
        scaler.transform(z.numpy()), y.numpy(), sample_weight=weights.numpy()
    )
    expected = reference.predict(scaler.transform(z.numpy()))
    np.testing.assert_allclose(readout(z).detach().numpy(), expected, atol=1e-8)
    np.testing.assert_allclose(
        readout.weight[0].detach().numpy(), reference.coef_ / scaler.scale_, rtol=1e-6, atol=1e-9
    )


def test_instances_fit_independently_in_one_batched_solve():
    problems = [design(seed=s) for s in range(3)]
    z = torch.stack([p[0] for p in problems])
    y = torch.stack([p[1] for p in problems])
    batched = Readout(6, 2, instances=3, dtype=torch.float64).fit(z, y, ridge=0.1)
    for e, (ze, ye) in enumerate(problems):
        single = Readout(6, 2, dtype=torch.float64).fit(ze, ye, ridge=0.1)
        torch.testing.assert_close(batched.weight[e], single.weight[0], rtol=0, atol=1e-12)
    torch.testing.assert_close(
        batched(z)[1],
        Readout(6, 2, dtype=torch.float64).fit(problems[1][0], problems[1][1], ridge=0.1)(z[1]),
        rtol=0,
        atol=1e-12,
    )


def test_batch_with_one_instance_pools_rows():
    z, y = design(rows=300)
    pooled = Readout(6, 2, dtype=torch.float64).fit(z.view(3, 100, 6), y.view(3, 100, 2))
    flat = Readout(6, 2, dtype=torch.float64).fit(z, y)
    torch.testing.assert_close(pooled.weight, flat.weight, rtol=0, atol=1e-12)


def test_float32_features_are_solved_in_float64():
    z, y = design()
    readout = Readout(6, 2).fit(z.float(), y.float())
    assert readout.weight.dtype == torch.float32
    reference = Readout(6, 2, dtype=torch.float64).fit(z.float().double(), y.float().double())
    torch.testing.assert_close(readout.weight.double(), reference.weight, rtol=0, atol=1e-6)


def test_gradient_training_reaches_the_closed_form_solution():
    z, y = design(rows=300, features=4, outputs=1)
    trained = Readout(4, 1, dtype=torch.float64)
    optimizer = torch.optim.Adam(trained.parameters(), lr=0.05)
    for _ in range(800):
        loss = (trained(z) - y).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    solved = Readout(4, 1, dtype=torch.float64).fit(z, y)
    torch.testing.assert_close(trained.coefficients(), solved.coefficients(), atol=1e-4, rtol=0)


def test_state_dict_round_trip():
    z, y = design()
    a = Readout(6, 2, dtype=torch.float64).fit(z, y)
    b = Readout(6, 2, dtype=torch.float64)
    b.load_state_dict(a.state_dict())
    assert torch.equal(a(z), b(z))


def test_bad_arguments():
    z, y = design()
    readout = Readout(6, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match="in_features"):
        Readout(0, 2)
    with pytest.raises(ValueError, match="ridge"):
        readout.fit(z, y, ridge=-1.0)
    with pytest.raises(ValueError, match="y must have the leading shape"):
        readout.fit(z, y[:-1])
    with pytest.raises(ValueError, match="z must have size 6"):
        readout.fit(z[:, :5], y)
    with pytest.raises(ValueError, match="y contains NaN"):
        readout.fit(z, torch.full_like(y, float("nan")))
    with pytest.raises(ValueError, match="sample_weight must be non-negative"):
        readout.fit(z, y, sample_weight=-torch.ones(200, dtype=torch.float64))
    with pytest.raises(ValueError, match="must be a multiple of 3"):
        Readout(6, 2, instances=3).fit(z.view(2, 100, 6).float(), y.view(2, 100, 2).float())
    stats = RidgeStatistics.from_data(z, y)
    with pytest.raises(ValueError, match="different problems"):
        stats + RidgeStatistics.from_data(z[:, :5], y)
    with pytest.raises(ValueError, match="no rows"):
        readout.fit(z[:0], y[:0])  # would replace fitted weights with arbitrary ones
    with pytest.raises(ValueError, match="no rows"):
        readout.fit(z, y, sample_weight=torch.zeros(200, dtype=torch.float64))
    with pytest.raises(TypeError, match="dtype"):
        Readout(6, 2, dtype=torch.int64)


def test_set_coefficients_takes_one_set_per_instance_with_the_bias_row_last():
    from torch_esn.search import ridge_path

    readout = Readout(3, 1, instances=4, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"coefficients must have shape \(4, 4, 1\)"):
        readout.set_coefficients(torch.ones(1, 4, 1))  # would broadcast to every instance
    with pytest.raises(ValueError, match=r"got \(4, 6, 1\)"):
        readout.set_coefficients(torch.ones(4, 6, 1))  # row 3 is not the bias of 6 rows
    with pytest.raises(ValueError, match="got list"):
        readout.set_coefficients([[0.0]])
    coefficients = torch.arange(16, dtype=torch.float64).view(4, 4, 1)
    readout.set_coefficients(coefficients)
    assert torch.equal(readout.coefficients(), coefficients)
    g = torch.Generator().manual_seed(0)
    stats = RidgeStatistics.from_data(
        torch.randn(4, 20, 3, generator=g, dtype=torch.float64),
        torch.randn(4, 20, 1, generator=g, dtype=torch.float64),
        instances=4,
    )
    with pytest.raises(ValueError, match=r"one ridge per instance \(4\), got 1"):
        ridge_path(stats, [1e-3])
    assert ridge_path(stats, [1e-3] * 4).shape == (4, 4, 1)
