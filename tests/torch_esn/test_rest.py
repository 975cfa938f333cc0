import pytest
import torch

from torch_esn import Reservoir


@pytest.mark.parametrize("leak_rate, per_instance", [(1.0, 1), (0.6, 2)])
def test_rest_state_is_where_a_constant_input_leaves_the_reservoir(leak_rate, per_instance):
    res = Reservoir(
        2,
        30,
        instances=3,
        density=0.2,
        leak_rate=leak_rate,
        input_scale=0.8,
        input_bias=0.2,
        seed=1,
        dtype=torch.float64,
    )
    u = torch.randn(
        3 * per_instance, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    h = torch.zeros(len(u), 30, dtype=torch.float64)
    for _ in range(3000):  # the reference: run the update itself until it stops moving
        h = res.step(u, h)
    rest = res.rest_state(u, iterations=200)
    torch.testing.assert_close(rest, h, rtol=0, atol=1e-10)
    torch.testing.assert_close(res.rest_state(u, tolerance=1e-13), h, rtol=0, atol=1e-10)
    errors = [
        (res.rest_state(u, iterations=k, tolerance=None) - h).abs().max() for k in (0, 10, 30)
    ]
    assert errors[0] > 1e-3  # the linear start alone is not the rest state,
    assert errors[0] > errors[1] > errors[2]  # and the refinement steps close in on it


def test_rest_state_of_selected_elements_equals_the_full_batch():
    res = Reservoir(1, 20, instances=4, density=0.3, input_bias=0.2, seed=2, dtype=torch.float64)
    u = torch.linspace(-1, 1, 4, dtype=torch.float64)[:, None]
    full = res.rest_state(u)
    picked = torch.tensor([3, 1])
    torch.testing.assert_close(
        res.rest_state(u[picked], instances=picked), full[picked], rtol=0, atol=1e-14
    )
    with pytest.raises(ValueError, match=r"instances must be an int64 tensor of shape \(2,\)"):
        res.rest_state(u[picked], instances=picked.int())
    with pytest.raises(ValueError, match=r"instances must lie in \[0, 4\)"):
        res.rest_state(u[picked], instances=torch.tensor([0, 4]))
    with pytest.raises(ValueError, match="iterations"):
        res.rest_state(u, iterations=-1)
    with pytest.raises(ValueError, match="feedback"):
        Reservoir(1, 20, feedback_size=1, seed=0).rest_state(u[:1].float())


def test_rest_state_gradients_match_finite_differences():
    res = Reservoir(
        1,
        20,
        instances=2,
        learnable=("input_scale",),
        input_bias=0.2,
        seed=0,
        dtype=torch.float64,
    )
    u = torch.tensor([[0.3], [-0.5]], dtype=torch.float64)
    res.rest_state(u, iterations=200).sum().backward()

    def total(scale: float) -> float:
        with torch.no_grad():
            res.input_scale.fill_(scale)
            return float(res.rest_state(u, iterations=200).sum())

    h = 1e-6
    numeric = (total(1.0 + h) - total(1.0 - h)) / (2 * h)  # both instances scaled together
    assert abs(float(res.input_scale.grad.sum()) - numeric) < 1e-5 * max(1.0, abs(numeric))


def test_a_near_singular_reservoir_starts_bounded_and_iterates_to_its_fixed_point():
    """Spectral radius equal to the decay with a real leading eigenvalue: aI − W_hh is
    near singular and its linearised fixed point is far outside the box ±1/a where every
    fixed point of tanh units lies."""
    res = Reservoir(
        1,
        30,
        seed=3,
        density=0.3,
        spectral_radius=1.0,
        leak_rate=0.5,
        input_bias=0.2,
        input_scale=0.5,
        dtype=torch.float64,
    )
    u = torch.full((1, 1), 0.5, dtype=torch.float64)
    drive = res.weight_ih[0] @ torch.tensor([0.5, 0.2], dtype=torch.float64)  # W_ih [u, b]
    linear = res.operator(live=False).linear_rest()[0] @ drive
    assert linear.abs().max() > 100  # the linearised start is no estimate here
    h = torch.zeros(1, 30, dtype=torch.float64)
    for _ in range(20_000):  # the reference: the update itself until it stops moving
        h = res.step(u, h)
    rest = res.rest_state(u, tolerance=1e-12, max_iterations=50_000)
    assert rest.abs().max() <= 1.0
    torch.testing.assert_close(rest, h, rtol=0, atol=1e-8)
    assert res.rest_state(u, tolerance=None).abs().max() <= 1.0  # 30 steps: bounded, not exact
    with pytest.warns(RuntimeWarning, match="still move by more than tolerance"):
        res.rest_state(u, tolerance=1e-15, max_iterations=40)


def test_iterating_to_a_tolerance_solves_each_row_on_its_own():
    res = Reservoir(
        1,
        25,
        instances=2,
        density=0.3,
        spectral_radius=0.95,
        leak_rate=0.3,
        input_bias=0.2,
        seed=5,
        dtype=torch.float64,
    )
    u = torch.linspace(-1, 1, 6, dtype=torch.float64)[:, None]
    every = torch.arange(6) // 3  # row r of instance r // 3, each row its own product
    full = res.rest_state(u, instances=every, tolerance=1e-9)
    rows = torch.tensor([4])
    alone = res.rest_state(u[rows], instances=every[rows], tolerance=1e-9)
    assert torch.equal(full[rows], alone)  # although its neighbours took other step counts
