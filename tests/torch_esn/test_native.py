"""The fused CPU kernel and every way of not having it."""

import os
import stat
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_esn import Readout, Reservoir, _native, native_status
from torch_esn.csr import CSR

needs_compiler = pytest.mark.skipif(
    not _native.available(), reason="no C compiler: the fused kernel is unavailable"
)


@pytest.fixture(autouse=True)
def _two_threads():
    """The kernels share batches out among torch's threads: test with two, whatever the test
    runner's default (one per pytest-xdist worker)."""
    from torch_esn.threads import threads

    with threads(2):
        yield


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """A loader that builds from scratch into an empty cache; the real one afterwards."""
    monkeypatch.setenv("TORCH_ESN_CACHE", str(tmp_path / "cache"))
    _native._loader.reset()
    yield tmp_path
    monkeypatch.undo()
    _native._loader.reset()


def fake_compiler(path, body: str) -> str:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


def reference_states(u):
    res = Reservoir(3, 40, leak_rate=0.4, density=0.2, seed=0, instances=2)
    with torch.no_grad():
        return res, res(u)[0]


@needs_compiler
def test_float32_native_and_torch_paths_agree(monkeypatch):
    res = Reservoir(3, 80, leak_rate=0.4, density=0.2, seed=0, instances=4)
    u = torch.randn(4, 300, 3)
    native, _ = res(u)
    monkeypatch.setattr(_native, "available", lambda: False)
    reference, _ = res(u)
    torch.testing.assert_close(native, reference, rtol=0, atol=2e-5)


@needs_compiler
def test_status_says_which_path_runs():
    status = native_status()
    assert status.available and os.path.isfile(status.library)
    assert "cc" in status.compiler or "gcc" in status.compiler


def test_disabled_by_the_environment(fresh, monkeypatch):
    monkeypatch.setenv("TORCH_ESN_NATIVE", "0")
    assert not _native.available()
    assert native_status() == _native.NativeStatus(False, "disabled by TORCH_ESN_NATIVE=0")
    u = torch.randn(2, 50, 3)
    _, states = reference_states(u)
    assert torch.isfinite(states).all()  # the torch path ran


def test_no_compiler_warns_once_and_falls_back(fresh, monkeypatch):
    monkeypatch.setenv("CC", str(fresh / "no-such-cc"))
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        assert not _native.available()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, not at every call
        assert not _native.available()
        _, states = reference_states(torch.randn(2, 50, 3))
    assert "no C compiler" in native_status().reason and torch.isfinite(states).all()


def test_the_compilers_message_reaches_the_user(fresh, monkeypatch):
    cc = fake_compiler(fresh / "cc", 'echo "broken.c:1: error: no such luck" >&2; exit 1\n')
    monkeypatch.setenv("CC", cc)
    with pytest.warns(RuntimeWarning, match="no such luck"):
        assert not _native.available()
    assert "failed (1)" in native_status().reason


def test_a_build_that_hangs_times_out(fresh, monkeypatch):
    cc = fake_compiler(
        fresh / "cc", 'if [ "$1" = "--version" ]; then echo slow; exit 0; fi\nsleep 30\n'
    )
    monkeypatch.setenv("CC", cc)
    monkeypatch.setattr(_native.build, "BUILD_TIMEOUT_S", 1)
    with pytest.warns(RuntimeWarning, match="did not finish within 1 s"):
        assert not _native.available()


def planned_build():
    """Build the library into the cache without loading it (as an earlier process did)."""
    compiler, flags, target, _ = _native.build._plan()
    assert _native.build._compile(compiler, flags, target) is None
    return target


@needs_compiler
def test_a_truncated_cached_library_is_rebuilt_not_loaded(fresh):
    library = planned_build()
    with open(library, "r+b") as f:  # what a full disk or a killed copy leaves behind
        f.truncate(os.path.getsize(library) // 3)
    assert not _native.build._intact(library)
    assert _native.available()  # the checksum caught it: rebuilt, not dlopen'ed (SIGBUS)
    assert native_status().library == str(library) and _native.build._intact(library)


@needs_compiler
def test_a_cached_library_that_will_not_load_is_rebuilt_once(fresh):
    library = planned_build()
    library.write_bytes(b"not an ELF file")  # intact by its checksum, but unloadable
    library.with_suffix(".sha256").write_text(_native.build._checksum(library))
    assert _native.available()
    assert native_status().library == str(library) and _native.build._intact(library)


@needs_compiler
def test_the_compiler_version_is_part_of_the_cache_key(fresh, monkeypatch):
    libraries = set()
    for version in ("1.0", "2.0"):
        cc = fake_compiler(
            fresh / f"cc-{version}",
            f'if [ "$1" = "--version" ]; then echo "fakecc {version}"; exit 0; fi\nexec cc "$@"\n',
        )
        monkeypatch.setenv("CC", cc)
        _native._loader.reset()
        assert _native.available()
        libraries.add(native_status().library)
    assert len(libraries) == 2


@needs_compiler
def test_old_libraries_are_pruned(fresh):
    cache = fresh / "cache"
    cache.mkdir()
    stale, recent = cache / "leaky-0000000000000000.so", cache / "leaky-1111111111111111.so"
    for path in (stale, recent):
        path.write_bytes(b"old build")
    old = 1_000_000_000  # 2001
    os.utime(stale, (old, old))
    assert _native.available()
    assert not stale.exists() and recent.exists()


@needs_compiler
def test_float64_tanh_is_within_three_ulp_of_libm():
    x = torch.cat(
        [
            torch.linspace(-25.0, 25.0, 200_001, dtype=torch.float64),
            torch.logspace(-12, 0, 20_001, dtype=torch.float64),
            torch.tensor([0.0, -0.0, float("nan")], dtype=torch.float64),
        ]
    )
    ours = torch.empty_like(x)
    _native._loader.load().tanh_f64_many(len(x), x.data_ptr(), ours.data_ptr())
    reference = torch.from_numpy(np.tanh(x.numpy()))
    ulp = torch.from_numpy(np.spacing(np.abs(reference.numpy())))
    finite = torch.isfinite(reference)
    assert ((ours - reference)[finite].abs() <= 3 * ulp[finite]).all()
    assert torch.isnan(ours[-1]) and ours[-3] == 0


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("density", [0.05, 1.0])  # the CSR and the dense weights
def test_block_kernels_agree_with_the_torch_path(monkeypatch, dtype, density):
    res = Reservoir(
        2, 60, leak_rate=0.3, density=density, seed=1, instances=3, feedback_size=1, dtype=dtype
    )
    assert (res.operator().csr is None) == (density == 1.0)
    u, fb, h0 = torch.randn(3 * 9, 50, 2, dtype=dtype), torch.randn(27, 50, 1, dtype=dtype), None
    h0 = 0.1 * torch.randn(27, 60, dtype=dtype)
    assert _native.runs_blocks(27, 3)
    # blocks narrower than an instance's 9 sequences: each instance runs as several blocks
    monkeypatch.setattr(_native, "BLOCK_BYTES", 2 * 60 * 4 * torch.finfo(dtype).bits // 8)
    native, last = res(u, h0, fb)
    only_last = res.last_state(u, h0, fb)
    monkeypatch.setattr(_native, "available", lambda: False)
    reference, _ = res(u, h0, fb)
    tolerance = 2e-5 if dtype == torch.float32 else 1e-13
    torch.testing.assert_close(native, reference, rtol=0, atol=tolerance)
    torch.testing.assert_close(only_last, last, rtol=0, atol=0)


@needs_compiler
def test_last_only_needs_several_sequences_per_instance():
    res = Reservoir(1, 20, instances=2, seed=0)
    operator = res.operator()
    u = torch.randn(2, 30, 1)
    assert operator.last_state(u, torch.zeros(2, 20)) is None  # one sequence each: chunked
    with pytest.raises(ValueError, match="last_only needs at least 4"):
        _native.leaky_sequence(
            u,
            operator.input_t.mT,
            operator.bias[:, 0],
            operator.weight,
            operator.csr,
            operator.retention,
            operator.leak_rate,
            torch.zeros(2, 20),
            last_only=True,
        )
    torch.testing.assert_close(res.last_state(u), res(u)[1], rtol=0, atol=0)


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_sparse_sequence_is_the_same_alone_and_among_others(dtype):
    # one sequence per instance runs the per-element kernel, four the block kernel: with
    # CSR weights both sum in the same order, bit for bit
    res = Reservoir(2, 400, density=0.02, leak_rate=0.4, input_bias=0.1, seed=3, dtype=dtype)
    assert res.operator().csr is not None
    u = torch.randn(4, 100, 2, dtype=dtype)
    with torch.no_grad():
        alone, _ = res(u[:1])
        together, _ = res(u)
    assert torch.equal(alone[0], together[0])
    op = Reservoir(2, 40, instances=2, density=0.2, seed=0, dtype=dtype).operator()
    with pytest.raises(ValueError, match="not a multiple"):
        _native.leaky_sequence(
            torch.randn(3, 20, 2, dtype=dtype), op.input_t.mT, op.bias[:, 0], op.weight, op.csr,
            op.retention, op.leak_rate, torch.zeros(3, 40, dtype=dtype),
        )  # fmt: skip


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_fused_advance_is_the_blend_of_its_tanh(dtype):
    """r h + λ tanh(a) per instance, for one and for C activations per state, and tanh(a)
    alone without states; float64 to rounding, float32 within the kernel's tanh error."""
    g = torch.Generator().manual_seed(0)
    h = torch.randn(3, 2, 50, generator=g, dtype=dtype)
    a = 4 * torch.randn(3, 2, 5, 50, generator=g, dtype=dtype)
    r, lam = torch.rand(3, generator=g, dtype=dtype), torch.rand(3, generator=g, dtype=dtype)
    tolerance = dict(rtol=0, atol=2e-6 if dtype == torch.float32 else 1e-15)
    expected = r.view(3, 1, 1, 1) * h.unsqueeze(2) + lam.view(3, 1, 1, 1) * torch.tanh(a)
    torch.testing.assert_close(_native.leaky_advance(h, a, r, lam), expected, **tolerance)
    single = _native.leaky_advance(h, a[:, :, 0], r, lam)
    torch.testing.assert_close(single, expected[:, :, 0], **tolerance)
    torch.testing.assert_close(_native.leaky_advance(None, a, r, lam), torch.tanh(a), **tolerance)
    with pytest.raises(ValueError, match="h must have shape"):
        _native.leaky_advance(h[:, :1], a, r, lam)


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("density", [0.05, 0.8])  # CSR and dense weights
@pytest.mark.parametrize("leak_rate", [0.4, 1.0])
def test_fused_candidate_steps_and_steps_match_torch(monkeypatch, dtype, density, leak_rate):
    res = Reservoir(
        3, 60, leak_rate=leak_rate, density=density, input_bias=0.2, seed=0, instances=4,
        dtype=dtype,
    )  # fmt: skip
    assert (res.operator().csr is None) == (density == 0.8)
    h = torch.randn(8, 60, dtype=dtype) * 0.5  # two states per instance
    u = torch.randn(8, 5, 3, dtype=dtype)  # five candidate inputs per state
    with torch.no_grad():
        fused, step = res.candidate_steps(u, h), res.step(u[:, 2], h)
        monkeypatch.setattr(_native, "available", lambda: False)
        reference, reference_step = res.candidate_steps(u, h), res.step(u[:, 2], h)
    tolerance = dict(rtol=0, atol=2e-6 if dtype == torch.float32 else 1e-14)
    torch.testing.assert_close(fused, reference, **tolerance)
    torch.testing.assert_close(step, reference_step, **tolerance)
    assert torch.equal(step, fused[:, 2])  # a step is the candidate of its input


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sparse_candidates_are_the_sequence_kernels_steps_bit_for_bit(dtype):
    # N = 403: rows taken four at a time and the three left over
    res = Reservoir(2, 403, density=0.02, leak_rate=0.4, input_bias=0.1, seed=3, dtype=dtype)
    assert res.operator().csr is not None
    u = torch.randn(1, 40, 2, dtype=dtype)
    with torch.no_grad():
        states, _ = res(u)  # the per-element sequence kernel (one sequence)
        h = torch.zeros(1, 403, dtype=dtype)
        for t in range(40):
            h = res.candidate_steps(u[:, t : t + 1], h)[:, 0]
            assert torch.equal(h, states[:, t])
    op = res.operator()
    with pytest.raises(ValueError, match="h must have shape"):
        _native.leaky_candidates(
            h.view(1, 1, -1)[..., :-1], u[:, None, :1], *op._native_candidate_inputs(),
            op.weight, op.csr, op.retention, op.leak_rate,
        )  # fmt: skip


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("density", [0.05, 0.8])  # CSR and dense weights
def test_candidate_steps_write_states_and_squares_into_a_wider_matrix(monkeypatch, native, density):
    if native and not _native.available():
        pytest.skip("no C compiler")
    res = Reservoir(2, 40, leak_rate=0.5, density=density, seed=1, instances=3)
    res = res.to(torch.float64)
    h = torch.randn(6, 40, dtype=torch.float64) * 0.5
    u = torch.randn(6, 4, 2, dtype=torch.float64)
    if not native:
        monkeypatch.setattr(_native, "available", lambda: False)
    with torch.no_grad():
        expected = res.candidate_steps(u, h)
        z = torch.full((6, 4, 90), float("nan"), dtype=torch.float64)  # [·, x, ·, x², ·]
        x, squares = z[..., 3:43], z[..., 45:85]
        assert res.candidate_steps(u, h, out=x, squares=squares) is x
    assert torch.equal(x, expected)
    assert torch.equal(squares, expected * expected)
    assert z[..., :3].isnan().all() and z[..., 43:45].isnan().all() and z[..., 85:].isnan().all()


@needs_compiler
def test_the_candidate_kernel_refuses_outputs_it_cannot_write_into():
    res = Reservoir(2, 30, density=0.1, seed=0, instances=2, dtype=torch.float64)
    h, u = torch.zeros(2, 1, 30, dtype=torch.float64), torch.zeros(2, 1, 3, 2, dtype=torch.float64)
    op = res.operator()
    args = (h, u, *op._native_candidate_inputs(), op.weight, op.csr, op.retention, op.leak_rate)
    wide = torch.zeros(2, 1, 3, 70, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"out must have shape \(2, 1, 3, 30\)"):
        _native.leaky_candidates(*args, out=wide)
    with pytest.raises(ValueError, match="evenly spaced rows"):
        _native.leaky_candidates(*args, out=wide[..., :30].transpose(2, 3).contiguous().mT)
    with pytest.raises(ValueError, match="squares must be laid out as out"):
        _native.leaky_candidates(*args, out=wide[..., :30], squares=wide.new_zeros(2, 1, 3, 30))
    with pytest.raises(ValueError, match="float64"):
        _native.leaky_candidates(*args, out=torch.zeros(2, 1, 3, 30, dtype=torch.float32))


def test_sliced_rows_hold_every_weight_of_the_csr_rows_in_their_order():
    # rows of very different lengths, empty ones among them, and N not a multiple of 8
    weight = torch.zeros(2, 13, 13, dtype=torch.float64)
    generator = torch.Generator().manual_seed(0)
    mask = torch.rand(2, 13, 13, generator=generator) < torch.linspace(0, 0.9, 13)[:, None]
    weight[mask] = torch.randn(int(mask.sum()), generator=generator, dtype=torch.float64)
    csr = CSR.from_dense(weight)
    lengths, base, width, rows, columns, values = csr.sliced(13)
    assert lengths.shape == rows.shape == (2, 16) and base.shape == width.shape == (2, 2)
    for e in range(2):
        assert sorted(rows[e].tolist()) == list(range(13)) + [13] * 3  # each row once
        assert lengths[e].tolist() == sorted(lengths[e].tolist(), reverse=True)
        for p in range(16):
            s, r = divmod(p, 8)
            assert int(width[e, s]) >= int(lengths[e, p])
            if rows[e, p] == 13:  # padding
                assert lengths[e, p] == 0
                continue
            row = weight[e, rows[e, p]]
            slots = base[e, s] + torch.arange(int(lengths[e, p])) * 8 + r
            assert torch.equal(columns[slots], row.nonzero()[:, 0].to(torch.int32))
            assert torch.equal(values[slots], row[row != 0])


@needs_compiler
def test_sparse_candidates_with_empty_and_long_rows_are_the_sequence_kernels_steps():
    res = Reservoir(2, 203, density=0.02, leak_rate=0.7, input_bias=0.1, seed=4, instances=2)
    res = res.to(torch.float64)
    with torch.no_grad():
        res.recurrent_basis[:, 3] = 0.0  # an empty row
        res.recurrent_basis[:, 5, :] = 0.01  # a full one
    assert res.operator().csr is not None
    u = torch.randn(2, 30, 2, dtype=torch.float64)
    with torch.no_grad():
        states, _ = res(u)
        h = torch.zeros(2, 203, dtype=torch.float64)
        for t in range(30):
            h = res.candidate_steps(u[:, t : t + 1], h)[:, 0]
            assert torch.equal(h, states[:, t])


@needs_compiler
def test_the_fused_path_needs_the_weights_dtype():
    res = Reservoir(3, 30, density=0.2, seed=0)  # float32 weights
    with torch.no_grad(), pytest.raises(RuntimeError, match="dtype"):
        res.candidate_steps(torch.randn(1, 2, 3, dtype=torch.float64), torch.zeros(1, 30))


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_fused_paths_take_an_empty_batch(dtype):
    # found by tests/test_properties.py: a float64 sequence of zero elements per instance
    r, lam = torch.zeros(2, dtype=dtype), torch.ones(2, dtype=dtype)
    empty = torch.empty(2, 0, 3, 7, dtype=dtype)
    assert _native.leaky_advance(None, empty, r, lam).shape == (2, 0, 3, 7)
    res = Reservoir(3, 30, instances=2, density=0.1, seed=0, dtype=dtype)
    with torch.no_grad():
        assert res.candidate_steps(
            torch.empty(0, 4, 3, dtype=dtype), torch.empty(0, 30, dtype=dtype)
        ).shape == (0, 4, 30)


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_cholesky_in_place_is_torchs_factor_bit_for_bit(dtype):
    g = torch.Generator().manual_seed(0)
    a = torch.randn(3, 37, 60, generator=g, dtype=dtype)
    system = a @ a.mT + torch.eye(37, dtype=dtype)
    system[1] = -system[1]  # not positive definite
    lower_before = system.tril(-1)
    expected, expected_info = torch.linalg.cholesky_ex(system.mT)
    info = _native.cholesky_upper(system)
    if info is None:
        pytest.skip("torch's library exports no LAPACK potrf here")
    assert info.tolist() == expected_info.tolist() and info[1] > 0 and info[0] == 0
    for e in (0, 2):
        assert torch.equal(system.mT[e].tril(), expected[e])
    assert torch.equal(system.tril(-1), lower_before)  # the other triangle is left alone
    # what it does not take, it leaves to torch
    assert _native.cholesky_upper(system.mT) is None
    assert _native.cholesky_upper(system.to(torch.float16)) is None


def test_ridge_solves_equal_with_and_without_the_in_place_cholesky(monkeypatch):
    from torch_esn import RidgeStatistics

    g = torch.Generator().manual_seed(1)
    z = torch.randn(4, 80, 21, generator=g, dtype=torch.float64)
    y = torch.randn(4, 80, 2, generator=g, dtype=torch.float64)
    stats = RidgeStatistics.from_data(z, y, instances=4, batch_invariant=True)
    stats.gram[2] = -stats.gram[2]  # Cholesky fails there: the least-squares rescue solves it
    fast = stats.solve(1e-2, standardize=True)
    monkeypatch.setattr(_native, "cholesky_upper", lambda system: None)
    assert torch.equal(stats.solve(1e-2, standardize=True), fast)


@pytest.mark.parametrize("where", ["a regular file", "an unwritable folder"])
def test_an_unwritable_cache_falls_back_to_torch_with_one_warning(fresh, monkeypatch, where):
    """TORCH_ESN_CACHE at a regular file (or in a folder that cannot be written): every
    forward, step and ridge fit still runs, on torch, and the status says why."""
    if where == "a regular file":
        cache = fresh / "not-a-folder"
        cache.write_text("")
    else:
        parent = fresh / "locked"
        parent.mkdir()
        cache = parent / "cache"
        monkeypatch.setattr(
            _native.build.tempfile,
            "TemporaryDirectory",
            lambda **_: (_ for _ in ()).throw(PermissionError(13, "Permission denied")),
        )
    monkeypatch.setenv("TORCH_ESN_CACHE", str(cache))
    _native._loader.reset()
    res = Reservoir(3, 20, density=0.2, seed=0)
    with pytest.warns(RuntimeWarning, match="cannot be written"):
        states, _ = res(torch.randn(1, 30, 3))
    assert torch.isfinite(states).all()
    res.step(torch.randn(1, 3), states[:, -1])
    Readout(20, 1, ridge=1e-3).fit(states[0], torch.randn(30, 1))
    status = native_status()
    assert not status.available and "TORCH_ESN_CACHE" in status.reason


@needs_compiler
def test_a_cached_kernel_writable_by_others_is_not_loaded(fresh):
    assert native_status().available  # built into the fresh cache
    library = Path(native_status().library)
    library.chmod(0o777)
    _native._loader.reset()
    with pytest.warns(RuntimeWarning, match="writable by others"):
        status = native_status()
    assert not status.available and "not loaded" in status.reason
