import numpy as np
import pytest
import torch

from torch_esn import sparse_random, spectral_radius_of
from torch_esn.weights import draw_bases, instance_generators


@pytest.mark.parametrize("n", [40, 700])  # dense eigendecomposition and ARPACK
def test_spectral_radius_matches_dense_eigenvalues(n):
    g = torch.Generator().manual_seed(3)
    w = sparse_random(n, n, 0.05, "normal", generator=g)
    expected = np.abs(np.linalg.eigvals(w.numpy())).max()
    assert spectral_radius_of(w) == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("distribution", ["binary", "uniform", "normal"])
def test_sparse_random_has_the_exact_count_and_distribution(distribution):
    g = torch.Generator().manual_seed(0)
    w = sparse_random(50, 40, 0.1, distribution, generator=g)
    values = w[w != 0]
    assert values.numel() == 200 and w.dtype == torch.float64
    if distribution == "binary":
        assert set(values.tolist()) <= {-1.0, 1.0}
    elif distribution == "uniform":
        assert float(values.abs().max()) <= 1.0
    else:  # normal: about unit variance
        assert 0.7 < float(values.std()) < 1.3


def test_bases_have_unit_radius_and_instances_follow_their_seeds():
    bases = draw_bases(
        30, 3, instances=3, density=0.2, distribution="uniform", input_density=0.5, seed=7
    )
    for e in range(3):
        radius = np.abs(np.linalg.eigvals(bases.recurrent[e].numpy())).max()
        assert radius == pytest.approx(1.0, rel=1e-9)
        single = draw_bases(
            30,
            3,
            instances=1,
            density=0.2,
            distribution="uniform",
            input_density=0.5,
            seed=7 + e,
        )
        assert torch.equal(single.recurrent[0], bases.recurrent[e])
        assert torch.equal(single.input[0], bases.input[e])
    assert bases.feedback is None


def test_instance_generators_reject_bad_seeds():
    with pytest.raises(ValueError, match="either seed or generator"):
        instance_generators(1, torch.Generator(), 2)
    with pytest.raises(ValueError, match="an integer or 3 integers"):
        instance_generators([1, 2], None, 3)
    torch.manual_seed(0)
    a = [g.initial_seed() for g in instance_generators(None, None, 3)]
    assert a[1] == a[0] + 1 and a[2] == a[0] + 2  # consecutive, as with an explicit seed


def test_bad_arguments():
    with pytest.raises(ValueError, match="density"):
        sparse_random(3, 3, 0.0)
    with pytest.raises(ValueError, match="distribution"):
        sparse_random(3, 3, 0.5, "cauchy")
    with pytest.raises(ValueError, match="square"):
        spectral_radius_of(torch.zeros(2, 3))
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        spectral_radius_of(np.zeros((2, 2)))
    # one nonzero off the diagonal of a 2 x 2 matrix: nilpotent (spectral radius 0)
    seed = next(
        s
        for s in range(100)
        if sparse_random(2, 2, 0.25, generator=torch.Generator().manual_seed(s)).diag().eq(0).all()
    )
    with pytest.raises(ValueError, match="nilpotent"):
        draw_bases(
            2, 1, instances=1, density=0.25, distribution="uniform", input_density=1.0, seed=seed
        )


def test_repeated_seeds_share_one_draw_equal_to_a_single_draw():
    common = dict(density=0.2, distribution="uniform", input_density=0.5, feedback_size=2)
    bases = draw_bases(25, 2, instances=4, seed=[3, 5, 3, 3], **common)
    for e, seed in enumerate([3, 5, 3, 3]):
        single = draw_bases(25, 2, instances=1, seed=seed, **common)
        assert torch.equal(bases.recurrent[e], single.recurrent[0])
        assert torch.equal(bases.input[e], single.input[0])
        assert torch.equal(bases.feedback[e], single.feedback[0])
    assert not torch.equal(bases.recurrent[0], bases.recurrent[1])
    bases.recurrent[0].zero_()  # copies, not views of one draw
    assert bases.recurrent[2].abs().sum() > 0
