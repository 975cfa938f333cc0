"""The fused CPU kernel and every way of not having it."""

import os
import stat
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_esn import Readout, Reservoir, _native, native_status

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
    monkeypatch.setattr(_native, "BLOCK_COLUMNS", 4)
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
