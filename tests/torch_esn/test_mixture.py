import numpy as np
import pytest
import torch
from sklearn.cluster import KMeans
from sklearn.datasets import make_blobs
from sklearn.mixture import GaussianMixture

from torch_esn import (
    ESN,
    GaussianMixtureGate,
    KMeansGate,
    MixtureOfReadouts,
    Readout,
    Reservoir,
    delay_embed,
)


def blobs(n=600, k=4, d=5, seed=0, spread=1.5):
    x, _ = make_blobs(n_samples=n, centers=k, n_features=d, cluster_std=spread, random_state=seed)
    return torch.from_numpy(x)


# ---------------------------------------------------------------- k-means
def test_kmeans_matches_sklearn_from_the_same_centres():
    x = blobs(spread=3.0)  # overlapping blobs: Lloyd needs several iterations
    init = x[:4].clone()
    ours = KMeansGate(4, 5, dtype=torch.float64, tol=1e-4).fit(x, init=init)
    ref = KMeans(4, init=init.numpy(), n_init=1, algorithm="lloyd", tol=1e-4).fit(x.numpy())
    assert float(ours.inertia[0]) == pytest.approx(ref.inertia_, rel=1e-9)
    np.testing.assert_array_equal(ours.predict(x).numpy(), ref.labels_)
    np.testing.assert_allclose(ours.centers[0].numpy(), ref.cluster_centers_, atol=1e-9)


def test_kmeans_plus_plus_finds_the_optimum_of_separated_blobs():
    x = blobs(k=5, spread=0.5)
    ours = KMeansGate(5, 5, n_init=4, seed=0, dtype=torch.float64).fit(x)
    ref = KMeans(5, n_init=10, random_state=0).fit(x.numpy())
    assert float(ours.inertia[0]) == pytest.approx(ref.inertia_, rel=1e-9)
    gate = ours(x)
    assert gate.shape == (600, 5) and torch.equal(gate.sum(-1), torch.ones(600, dtype=x.dtype))


def test_kmeans_instances_equal_separate_fits():
    data = torch.stack([blobs(seed=s, spread=2.5) for s in range(3)])
    init = data[:, :4].clone()
    batched = KMeansGate(4, 5, instances=3, dtype=torch.float64).fit(data, init=init)
    for e in range(3):
        single = KMeansGate(4, 5, dtype=torch.float64).fit(data[e], init=init[e])
        torch.testing.assert_close(batched.centers[e], single.centers[0], rtol=0, atol=1e-12)
    assert batched(data).shape == (3, 600, 4)


def test_kmeans_same_seed_same_fit_and_state_dict_round_trip():
    x = blobs(spread=3.0).float()
    a = KMeansGate(4, 5, seed=3).fit(x)
    b = KMeansGate(4, 5, seed=3).fit(x)
    assert torch.equal(a.centers, b.centers)
    c = KMeansGate(4, 5)
    c.load_state_dict(a.state_dict())
    assert torch.equal(c.predict(x), a.predict(x))


# ---------------------------------------------------------------- EM
@pytest.mark.parametrize("covariance", ["full", "diag", "spherical"])
def test_gaussian_mixture_matches_sklearn_from_the_same_parameters(covariance):
    x = blobs(k=3, d=4, spread=2.0)
    K, D = 3, 4
    weights = torch.full((K,), 1 / K, dtype=torch.float64)
    means = x[[0, 1, 2]].clone()
    cov = {
        "full": torch.eye(D, dtype=torch.float64).expand(K, D, D) * 4.0,
        "diag": torch.full((K, D), 4.0, dtype=torch.float64),
        "spherical": torch.full((K,), 4.0, dtype=torch.float64),
    }[covariance]
    ours = GaussianMixtureGate(
        K, D, covariance=covariance, tol=1e-6, max_iter=500, dtype=torch.float64
    )
    ours.fit(x, init=dict(weights=weights, means=means, covariances=cov))
    ref = GaussianMixture(
        K,
        covariance_type=covariance,
        tol=1e-6,
        max_iter=500,
        weights_init=weights.numpy(),
        means_init=means.numpy(),
        precisions_init=np.linalg.inv(cov.numpy()) if covariance == "full" else 1 / cov.numpy(),
    )
    ref.fit(x.numpy())
    assert float(ours.log_likelihood(x)[0]) == pytest.approx(ref.score(x.numpy()), abs=1e-8)
    assert int(ours.n_iter[0]) == ref.n_iter_
    np.testing.assert_allclose(ours(x).numpy(), ref.predict_proba(x.numpy()), atol=1e-6)


def test_gaussian_mixture_kmeans_init_reaches_sklearn_likelihood():
    x = blobs(k=3, d=3, spread=1.0)
    ours = GaussianMixtureGate(3, 3, seed=0, dtype=torch.float64).fit(x)
    ref = GaussianMixture(3, random_state=0).fit(x.numpy())
    assert float(ours.log_likelihood(x)[0]) == pytest.approx(ref.score(x.numpy()), abs=1e-3)
    m = ours(x)
    torch.testing.assert_close(m.sum(-1), torch.ones(600, dtype=torch.float64))


def test_gaussian_mixture_instances_equal_separate_fits_and_state_dict():
    data = torch.stack([blobs(k=2, d=3, seed=s, spread=2.0) for s in range(3)])
    init = dict(
        weights=torch.full((3, 2), 0.5, dtype=torch.float64),
        means=data[:, :2].clone(),
        covariances=torch.full((3, 2, 3), 3.0, dtype=torch.float64),
    )
    gate = GaussianMixtureGate(
        2, 3, covariance="diag", instances=3, tol=1e-4, dtype=torch.float64
    ).fit(data, init=init)
    for e in range(3):
        single = GaussianMixtureGate(2, 3, covariance="diag", tol=1e-4, dtype=torch.float64)
        single.fit(data[e], init={k: t[e] for k, t in init.items()})
        assert int(single.n_iter[0]) == int(gate.n_iter[e])
        torch.testing.assert_close(single.means[0], gate.means[e], rtol=0, atol=1e-10)
    copy = GaussianMixtureGate(2, 3, covariance="diag", instances=3, dtype=torch.float64)
    copy.load_state_dict(gate.state_dict())
    assert torch.equal(copy(data), gate(data))


# ---------------------------------------------------------------- mixture of readouts
def piecewise(n=2000, seed=0):
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 1, generator=g, dtype=torch.float64) * 2 - 1
    y = torch.where(u < 0, 2 * u + 1, 1 - u)  # a tent: no single line fits it
    return u, y


def test_one_component_equals_a_plain_readout_exactly():
    z = torch.randn(500, 6, dtype=torch.float64)
    y = torch.randn(500, 2, dtype=torch.float64)
    for gate in (
        KMeansGate(1, 6, dtype=torch.float64),
        GaussianMixtureGate(1, 6, dtype=torch.float64),
    ):
        mor = MixtureOfReadouts(gate, 6, 2, ridge=0.1, dtype=torch.float64).fit(z, y, v=z)
        plain = Readout(6, 2, ridge=0.1, dtype=torch.float64).fit(z, y)
        assert torch.equal(mor(z, v=z), plain(z))


def test_k_means_mixture_fits_a_piecewise_linear_target():
    u, y = piecewise()
    plain = Readout(1, 1, dtype=torch.float64).fit(u, y)
    mor = MixtureOfReadouts(
        KMeansGate(2, 1, seed=0, dtype=torch.float64), 1, 1, dtype=torch.float64
    ).fit(u, y, v=u)
    plain_mse = (plain(u) - y).square().mean()
    mor_mse = (mor(u, v=u) - y).square().mean()
    assert plain_mse > 0.05
    assert mor_mse < 1e-3 * plain_mse


def test_hard_gate_readouts_equal_per_cluster_regressions():
    u, y = piecewise()
    z = torch.cat([u, u.square()], -1)
    gate = KMeansGate(3, 1, seed=1, dtype=torch.float64)
    mor = MixtureOfReadouts(gate, 2, 1, ridge=0.01, dtype=torch.float64).fit(z, y, v=u)
    labels = gate.predict(u)
    for k in range(3):
        rows = labels == k
        single = Readout(2, 1, ridge=0.01, dtype=torch.float64).fit(z[rows], y[rows])
        torch.testing.assert_close(mor.experts.weight[k], single.weight[0], rtol=0, atol=1e-10)


@pytest.mark.parametrize("weighting", ["squared", "linear"])
def test_soft_gate_weighted_regressions(weighting):
    u, y = piecewise(600)
    gate = GaussianMixtureGate(2, 1, seed=0, dtype=torch.float64)
    mor = MixtureOfReadouts(gate, 1, 1, weighting=weighting, dtype=torch.float64)
    mor.fit(u, y, v=u)
    m = gate(u)
    for k in range(2):
        w = m[:, k] ** (2 if weighting == "squared" else 1)
        single = Readout(1, 1, dtype=torch.float64).fit(u, y, sample_weight=w)
        torch.testing.assert_close(mor.experts.weight[k], single.weight[0], rtol=0, atol=1e-9)


def test_empty_cluster_falls_back_to_the_global_readout():
    u, y = piecewise(400)
    gate = KMeansGate(3, 1, dtype=torch.float64, max_iter=1)
    gate.fit(u, init=torch.tensor([[-0.5], [0.5], [50.0]], dtype=torch.float64))
    mor = MixtureOfReadouts(gate, 1, 1, dtype=torch.float64).fit(u, y, v=u, fit_gate=False)
    assert mor.fallback.tolist() == [[False, False, True]]
    plain = Readout(1, 1, dtype=torch.float64).fit(u, y)
    torch.testing.assert_close(mor.experts.weight[2], plain.weight[0], rtol=0, atol=1e-12)
    far = torch.tensor([[49.0]], dtype=torch.float64)
    assert torch.isfinite(mor(far, v=far)).all()


def test_esn_accepts_a_mixture_readout_in_fit_and_generate():
    t = torch.arange(1500, dtype=torch.float64)
    s = (0.5 * torch.sin(0.2 * t) + 0.2 * torch.sin(0.05 * t)).view(1, -1, 1)
    reservoir = Reservoir(
        1, 60, leak_rate=0.5, input_scale=0.5, input_bias=0.2, seed=0, dtype=torch.float64
    )
    F = 61
    mor = MixtureOfReadouts(
        KMeansGate(3, 60, seed=0, dtype=torch.float64), F, 1, ridge=1e-8, dtype=torch.float64
    )
    esn = ESN(reservoir, 1, readout=mor).fit(s[:, :999], s[:, 1:1000], washout=100)
    prediction, h = esn(s[:, :999])
    assert (prediction[:, 100:] - s[:, 101:1000]).abs().max() < 1e-3
    generated, _ = esn.generate(100, s[:, 999], h)
    assert (generated - s[:, 1000:1100]).abs().max() < 1e-2
    # a delay embedding as gate features instead of the echo state
    v = delay_embed(s[:, :999], dim=4)
    mor_e = MixtureOfReadouts(
        KMeansGate(3, 4, seed=0, dtype=torch.float64), F, 1, ridge=1e-8, dtype=torch.float64
    )
    esn_e = ESN(reservoir, 1, readout=mor_e).fit(
        s[:, :999], s[:, 1:1000], washout=100, gate_features=v
    )
    pred_e, _ = esn_e(s[:, :999], gate_features=v)
    assert (pred_e[:, 100:] - s[:, 101:1000]).abs().max() < 1e-3


def test_mixture_state_dict_round_trip():
    u, y = piecewise(300)
    a = MixtureOfReadouts(KMeansGate(2, 1, seed=0), 1, 1).fit(u.float(), y.float(), v=u.float())
    b = MixtureOfReadouts(KMeansGate(2, 1), 1, 1)
    b.load_state_dict(a.state_dict())
    assert torch.equal(a(u.float(), v=u.float()), b(u.float(), v=u.float()))


def test_delay_embedding():
    s = torch.arange(1.0, 6.0).view(5, 1)
    v = delay_embed(s, dim=3, stride=2)
    assert v.tolist() == [[1, 0, 0], [2, 0, 0], [3, 1, 0], [4, 2, 0], [5, 3, 1]]


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_components"):
        KMeansGate(0, 3)
    with pytest.raises(ValueError, match="covariance"):
        GaussianMixtureGate(2, 3, covariance="tied")
    with pytest.raises(ValueError, match="fewer than num_components"):
        KMeansGate(5, 1).fit(torch.zeros(3, 1))
    with pytest.raises(ValueError, match="v must have size 2"):
        KMeansGate(2, 2).fit(torch.zeros(10, 3))
    mor = MixtureOfReadouts(KMeansGate(2, 1), 1, 1)
    with pytest.raises(ValueError, match="gate features v"):
        mor(torch.zeros(3, 1))
