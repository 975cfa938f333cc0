import pytest
import torch

from torch_esn import Reservoir, _native
from torch_esn.csr import CSR, prefer_dense, prefer_dense_blocks


def test_one_dense_or_sparse_rule():
    # sparse reservoirs take CSR products, dense ones batched dense products
    assert not prefer_dense(30, 100, 30 * 400, 8)  # density 0.04: CSR
    assert prefer_dense(1, 100, 5000, 8)  # density 0.5: dense
    sparse = Reservoir(1, 100, density=0.04, seed=0).operator()
    dense = Reservoir(1, 100, density=0.5, seed=0).operator()
    assert sparse.csr is not None and dense.csr is None


def test_the_block_kernels_take_csr_up_to_a_third_dense(monkeypatch):
    assert not prefer_dense_blocks(1, 100, 3000)  # density 0.3
    assert prefer_dense_blocks(1, 100, 5000)  # density 0.5
    # density 0.1 at N = 100: dense for one state per instance, CSR for blocks of them
    res = Reservoir(3, 100, density=0.1, leak_rate=0.5, seed=0, dtype=torch.float64)
    operator = res.operator()
    assert operator.csr is None and operator.block_csr() is not None
    assert Reservoir(3, 100, density=0.5, seed=0).operator().block_csr() is None
    # the block path (8 sequences) runs on CSR and gives the per-element path's (dense)
    # states, each sequence run alone
    taken = []

    def spy(*arguments, **keywords):
        taken.append(arguments[4] is not None)  # the csr argument
        return leaky_sequence(*arguments, **keywords)

    leaky_sequence = _native.leaky_sequence
    monkeypatch.setattr(_native, "leaky_sequence", spy)
    u = torch.randn(8, 40, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        together, _ = res(u)
        alone = torch.cat([res(u[b : b + 1])[0] for b in range(8)])
    assert taken == [True] + [False] * 8
    torch.testing.assert_close(together, alone, rtol=1e-12, atol=1e-13)


def test_csr_form_equals_the_dense_weights():
    res = Reservoir(1, 40, instances=3, density=0.05, seed=2, dtype=torch.float64)
    csr = CSR.from_dense(res.weight_hh)
    assert torch.equal(csr.block_diagonal.to_dense(), torch.block_diag(*res.weight_hh))
    pointers = csr.instance_row_pointers(40)
    assert pointers.shape == (3, 41) and int(pointers[-1, -1]) == csr.values.numel()
    e, i = 1, 7  # row i of instance e, in its own block's columns
    span = slice(int(pointers[e, i]), int(pointers[e, i + 1]))
    row = torch.zeros(40, dtype=torch.float64)
    row[csr.columns[span].long()] = csr.values[span]
    assert torch.equal(row, res.weight_hh[e, i])


@pytest.mark.parametrize("density", [0.05, 0.5])  # CSR and dense recurrent products
@pytest.mark.parametrize("k", [1, 3])  # elements per instance
def test_operator_step_equals_the_live_update(density, k):
    res = Reservoir(
        2,
        30,
        instances=2,
        density=density,
        leak_rate=0.7,
        input_bias=0.2,
        seed=1,
        dtype=torch.float64,
    )
    u = torch.randn(2 * k, 2, dtype=torch.float64)
    h = torch.randn(2 * k, 30, dtype=torch.float64) * 0.3
    cached = res.operator(live=False).step(u.view(2, k, 2), h.view(2, k, 30)).reshape(-1, 30)
    live = res.operator(live=True).step(u.view(2, k, 2), h.view(2, k, 30)).reshape(-1, 30)
    expected = (1 - 0.7) * h + 0.7 * torch.tanh(
        torch.einsum("bm,bnm->bn", u, res.weight_ih[:, :, :2].repeat_interleave(k, 0))
        + 0.2 * res.weight_ih[:, :, 2].repeat_interleave(k, 0)
        + torch.einsum("bj,bij->bi", h, res.weight_hh.repeat_interleave(k, 0))
    )
    torch.testing.assert_close(cached, expected, rtol=0, atol=1e-13)
    torch.testing.assert_close(live, expected, rtol=0, atol=1e-13)


def test_the_operator_is_cached_until_a_weight_or_coefficient_changes():
    res = Reservoir(1, 20, density=0.3, seed=0)
    first = res.operator()
    assert res.operator() is first
    with torch.no_grad():
        res.spectral_radius.mul_(0.5)  # in place: the version counter moves
    second = res.operator()
    assert second is not first
    torch.testing.assert_close(second.weight, 0.5 * first.weight)
    res.double()  # new storage
    assert res.operator() is not second and res.operator().weight.dtype == torch.float64


def test_live_operator_carries_gradients_and_no_plain_shortcut():
    res = Reservoir(1, 10, density=0.5, leak_rate=1.0, learnable=("leak_rate",), seed=0)
    operator = res.operator()  # grad mode with a learnable coefficient: live
    assert not operator.plain and operator.leak_rate.requires_grad
    with torch.no_grad():
        assert res.operator().plain  # λ = 1 everywhere: x' = tanh(·)
