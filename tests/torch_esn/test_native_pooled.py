"""The block kernels' pooled harvest (each sequence run to its own length; the sums and last
states of its states) and their panels of elements, against per-sequence runs."""

import pytest
import torch

from torch_esn import Reservoir, _native
from torch_esn.classification import SequenceClassifier
from torch_esn.csr import CSR

from .test_native import needs_compiler

pytestmark = needs_compiler


@pytest.fixture(autouse=True)
def _two_threads():
    from torch_esn.threads import threads

    with threads(2):
        yield


def batch(E, k, T, M, N, dtype, seed=0):
    """Inputs (E·k, T, M) padded with NaN after unsorted random lengths in [1, T], and a
    random initial state."""
    g = torch.Generator().manual_seed(seed)
    lengths = torch.randint(1, T + 1, (E * k,), generator=g)
    lengths[0] = T  # the longest, and a sequence of one step
    lengths[1] = 1
    u = torch.randn(E * k, T, M, generator=g, dtype=torch.float64).to(dtype)
    u[torch.arange(T) >= lengths[:, None]] = float("nan")  # past the ends: never read
    h0 = (0.3 * torch.randn(E * k, N, generator=g, dtype=torch.float64)).to(dtype)
    return u, lengths, h0


def pooled(op, u, h0, lengths):
    return _native.leaky_pooled(
        u, op.input_t.mT, op.bias[:, 0], op.weight, op.block_csr(), op.retention,
        op.leak_rate, h0, lengths,
    )  # fmt: skip


def each_alone(op, u, h0, lengths):
    """Every sequence run alone to its own length on the per-element kernel (sparse
    weights: the block kernels' sums, in the same order): (sums, last states)."""
    k = len(u) // op.instances
    sums, lasts = [], []
    for b in range(len(u)):
        e, T = b // k, int(lengths[b])
        csr = None if op.block_csr() is None else CSR.from_dense(op.weight[e : e + 1])
        states = _native.leaky_sequence(
            u[b : b + 1, :T], op.input_t.mT[e : e + 1], op.bias[e : e + 1, 0],
            op.weight[e : e + 1], csr, op.retention[e : e + 1], op.leak_rate[e : e + 1],
            h0[b : b + 1],
        )[0]  # fmt: skip
        sums.append(states.double().sum(0))
        lasts.append(states[-1])
    return torch.stack(sums), torch.stack(lasts)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("per_instance", [5, 70])  # one block of one panel; several panels
def test_pooled_sums_and_last_states_are_those_of_each_sequence_run_alone(dtype, per_instance):
    res = Reservoir(
        3, 48, instances=2, density=0.1, leak_rate=0.4, input_bias=0.2, seed=1, dtype=dtype
    )
    op = res.operator()
    assert op.block_csr() is not None
    u, lengths, h0 = batch(2, per_instance, 23, 3, 48, dtype)
    total, last = pooled(op, u, h0, lengths)
    sums, lasts = each_alone(op, u, h0, lengths)
    assert torch.equal(last, lasts)  # bit for bit
    tolerance = 1e-5 if dtype == torch.float32 else 1e-13
    torch.testing.assert_close(total.double(), sums, rtol=tolerance, atol=tolerance)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_pooled_dense_weights_agree_with_the_torch_path(monkeypatch, dtype):
    res = Reservoir(2, 40, instances=3, density=1.0, leak_rate=0.6, seed=2, dtype=dtype)
    op = res.operator()
    assert op.block_csr() is None  # the dense block kernel
    u, lengths, h0 = batch(3, 37, 19, 2, 40, dtype, seed=3)
    total, last = op.pooled(u, h0, lengths)
    monkeypatch.setattr(_native, "available", lambda: False)
    with torch.no_grad():
        states, _ = res(u.nan_to_num(), h0)
    valid = (torch.arange(19) < lengths[:, None]).unsqueeze(-1)
    tolerance = 2e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(total, (states * valid).sum(1), rtol=tolerance, atol=tolerance)
    torch.testing.assert_close(
        last, states[torch.arange(len(u)), lengths - 1], rtol=tolerance, atol=tolerance
    )


def test_panels_of_a_wide_block_give_the_per_element_kernels_states(monkeypatch):
    # 70 sequences in one block: panels of 32, 32 and 6 elements (the last padded to 8)
    monkeypatch.setattr(_native, "BLOCK_BYTES", 1 << 30)
    res = Reservoir(2, 400, density=0.02, leak_rate=0.5, seed=4, dtype=torch.float64)
    assert res.operator().csr is not None  # a sequence alone runs the sparse kernel too
    u = torch.randn(70, 20, 2, dtype=torch.float64)
    with torch.no_grad():
        together, _ = res(u)
        for b in (0, 40, 66):  # the first, second and last panel
            alone, _ = res(u[b : b + 1])
            assert torch.equal(together[b], alone[0])


def test_pooled_needs_several_sequences_per_instance():
    op = Reservoir(1, 20, instances=2, seed=0).operator()
    u, lengths, h0 = batch(2, 3, 10, 1, 20, torch.float32)
    assert op.pooled(u, h0, lengths) is None
    with pytest.raises(ValueError, match="at least 4 batch elements"):
        pooled(op, u, h0, lengths)
    u, lengths, h0 = batch(2, 4, 10, 1, 20, torch.float32)
    for bad in (lengths + 10, lengths - lengths, lengths.int()):
        with pytest.raises(
            ValueError, match=r"lengths must be a \(8,\) int64 tensor of values in \[1, 10\]"
        ):
            pooled(op, u, h0, bad)


@pytest.mark.parametrize("pooling", ["last", "mean", "mean+last"])
def test_the_classifiers_pooled_features_equal_its_padded_runs(monkeypatch, pooling):
    res = Reservoir(2, 30, instances=2, density=0.2, leak_rate=0.5, seed=5, dtype=torch.float64)
    u, lengths, _ = batch(2, 20, 25, 2, 30, torch.float64, seed=6)
    u = u.nan_to_num(99.0)
    model = SequenceClassifier(res, 3, pooling=pooling)
    fused, _ = model.features(u, lengths)
    monkeypatch.setenv("TORCH_ESN_NATIVE", "0")  # the torch path, in groups of similar length
    padded, _ = model.features(u, lengths)
    torch.testing.assert_close(fused, padded, rtol=1e-12, atol=1e-13)
