import numpy as np
import pytest
import torch
from sklearn.cluster import KMeans
from sklearn.datasets import make_blobs
from sklearn.mixture import GaussianMixture

from torch_esn import GaussianMixtureGate, KMeansGate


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


def test_kmeans_float32_instances_equal_separate_fits_bit_for_bit():
    """More changed rows than one chunk of the running sums, across two instances: each
    instance's centres must not depend on the other's rows."""
    g = torch.Generator().manual_seed(0)
    v = torch.randn(2, 10_000, 4, generator=g) * 3 + 10
    init = v[:, :5].clone()
    both = KMeansGate(5, 4, instances=2).fit(v, init=init)
    alone = KMeansGate(5, 4).fit(v[1], init=init[1])
    assert torch.equal(both.n_iter[1:], alone.n_iter)
    assert torch.equal(both.centers[1], alone.centers[0])


def test_kmeans_centres_are_the_means_of_their_rows_after_a_cluster_shrinks():
    """A centre that once held many rows and ends with few: its running sum must not keep
    the rounding of the rows that left (float32 rows, float64 sums)."""
    g = torch.Generator().manual_seed(1)
    v = torch.cat(
        [1000 + torch.randn(60_000, 1, generator=g), 1020 + torch.randn(600, 1, generator=g)]
    )
    init = torch.tensor([[999.0], [1005.0]])
    gate = KMeansGate(2, 1, tol=0.0).fit(v, init=init)
    labels = gate.predict(v)
    exact = torch.stack([v[labels == k].double().mean(0) for k in range(2)])
    torch.testing.assert_close(gate.centers[0].double(), exact, rtol=0, atol=1e-4)


def test_kmeans_is_translation_invariant_and_its_tolerance_exact_far_from_the_origin():
    """The stopping tolerance is tol × the mean feature variance; far from the origin the
    cheap form of that variance cancels, and the exact one must be taken."""
    from torch_esn.gates._common import mean_feature_variance, squared_norms

    x = torch.stack([blobs(spread=3.0), blobs(seed=1, spread=3.0) + 1e7])
    exact = x.var(dim=1, unbiased=False).mean(-1)
    torch.testing.assert_close(mean_feature_variance(x, squared_norms(x)), exact, rtol=1e-9, atol=0)
    init = x[:, :4].clone()
    gate = KMeansGate(4, 5, instances=2, dtype=torch.float64).fit(x, init=init)
    moved = KMeansGate(4, 5, dtype=torch.float64).fit(x[1] - 1e7, init=init[1] - 1e7)
    assert torch.equal(gate.n_iter[1:], moved.n_iter)
    torch.testing.assert_close(gate.centers[1] - 1e7, moved.centers[0], rtol=0, atol=1e-6)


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


# ---------------------------------------------------------------- shared behaviour
@pytest.mark.parametrize(
    "make", [lambda: KMeansGate(2, 2, seed=0), lambda: GaussianMixtureGate(2, 2, seed=0)]
)
def test_non_finite_rows_get_no_component_and_unfitted_gates_refuse(make):
    gate = make().double()
    v = torch.tensor([[0.0, 0.0], [5.0, 5.0]], dtype=torch.float64)
    with pytest.raises(RuntimeError, match="not fitted"):
        gate(v)
    gate.fit(torch.cat([v + 0.1 * torch.randn(50, 2, dtype=torch.float64) for v in v]))
    m = gate(torch.tensor([[0.0, 0.0], [float("nan"), 1.0], [5.0, 5.0]], dtype=torch.float64))
    assert torch.isnan(m[1]).all() and torch.isfinite(m[[0, 2]]).all()
    assert m[0].argmax() != m[2].argmax()
    with pytest.raises(ValueError, match="v contains NaN"):
        make().double().fit(torch.full((10, 2), float("nan"), dtype=torch.float64))
    copy = make().double()
    copy.load_state_dict(gate.state_dict())  # fitted travels with the state
    assert torch.equal(copy(v), gate(v))


def test_kmeans_predict_marks_non_finite_rows():
    gate = KMeansGate(2, 1, seed=0, dtype=torch.float64).fit(
        torch.linspace(-1, 1, 20)[:, None].double()
    )
    labels = gate.predict(torch.tensor([[-1.0], [float("inf")], [1.0]], dtype=torch.float64))
    assert labels[1] == -1 and {int(labels[0]), int(labels[2])} == {0, 1}


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_components"):
        KMeansGate(0, 3)
    with pytest.raises(ValueError, match="covariance"):
        GaussianMixtureGate(2, 3, covariance="tied")
    with pytest.raises(ValueError, match="fewer than num_components"):
        KMeansGate(5, 1).fit(torch.zeros(3, 1))
    with pytest.raises(ValueError, match="v must have size 2"):
        KMeansGate(2, 2).fit(torch.zeros(10, 3))
    with pytest.raises(TypeError, match=r"v must be a torch\.Tensor"):
        KMeansGate(2, 2).fit([[0.0, 1.0]])


def test_kmeans_refuses_initial_centres_of_the_wrong_shape():
    x = blobs()
    with pytest.raises(ValueError, match=r"init must be \(K, D\)"):
        KMeansGate(4, 5, dtype=torch.float64).fit(x, init=x[:3])
