"""Building and caching the fused kernel: compile ``leaky.c`` once with the system C
compiler into a cache folder (``$TORCH_ESN_CACHE`` or ``~/.cache/torch_esn``), check it,
load it with :mod:`ctypes` and declare its functions; :func:`status` says which path runs
and why."""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

_SOURCES = tuple(Path(__file__).with_name(name) for name in ("leaky.c", "block.c", "tuned.c"))
_HEADERS = (Path(__file__).with_name("tanh.h"),)  # included by both: part of the cache key
BUILD_TIMEOUT_S = 120
PRUNE_AFTER_DAYS = 30


@dataclass(frozen=True)
class NativeStatus:
    """Which path a gradient-free CPU sequence takes, and why.

    Attributes:
        available: whether the fused kernel is used.
        reason: a sentence saying why (or why not).
        library: path of the loaded shared library, if any.
        compiler: the compiler command and its version line, if one was found.
    """

    available: bool
    reason: str
    library: str | None = None
    compiler: str | None = None


class _Loader:
    """Builds and loads the kernel once per process, thread-safely."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.library: ctypes.CDLL | None = None
        self.status: NativeStatus | None = None

    def load(self) -> ctypes.CDLL | None:
        if self.status is None:
            with self.lock:
                if self.status is None:
                    self.library, self.status = _build_and_load()
                    if not self.status.available:
                        warnings.warn(
                            "torch_esn: the fused CPU kernel is unavailable, sequences run on "
                            f"the (slower) torch path: {self.status.reason}",
                            RuntimeWarning,
                            stacklevel=3,
                        )
        return self.library

    def reset(self) -> None:
        """Forget the loaded kernel (tests use this to exercise the build paths)."""
        with self.lock:
            self.library, self.status = None, None


_loader = _Loader()


def _cpu_identity() -> str | None:
    """The CPU's model and feature flags, so a ``-march=native`` build is not reused elsewhere."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return None
    wanted = [line for line in lines if line.startswith(("model name", "flags", "Features"))]
    return "\n".join(sorted(set(wanted))) or None


def _cache_dir() -> Path:
    root = os.environ.get("TORCH_ESN_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "torch_esn"


def _compiler_version(compiler: str) -> str | None:
    try:
        result = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    lines = (result.stdout or result.stderr).strip().splitlines()
    return lines[0] if result.returncode == 0 and lines else None


def _checksum(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(target: Path) -> bool:
    """Whether ``target`` is the file its build wrote: a truncated or corrupt library would
    crash the process when loaded (SIGBUS), so it is checked before ``dlopen``."""
    sidecar = target.with_suffix(".sha256")
    try:
        return target.is_file() and sidecar.read_text().strip() == _checksum(target)
    except OSError:
        return False


def _compile(compiler: str, flags: list[str], target: Path) -> str | None:
    """Compile into ``target`` atomically (with its checksum file); the compiler's message
    on failure, None on success (an unwritable cache is a failure like any other: the
    caller falls back to torch)."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        return _compile_in(compiler, flags, target)
    except OSError as error:
        return (
            f"the kernel cache {target.parent} cannot be written ({error}); set "
            "TORCH_ESN_CACHE to a private, writable folder"
        )


def _private(path: Path) -> str | None:
    """Why a cached library may not be trusted, or None: the library and its folder must
    belong to this user and be writable by no one else, since whoever can write them
    chooses the code this process runs (the checksum beside it only detects truncation)."""
    getuid = getattr(os, "getuid", None)
    for item in (path.parent, path):
        info = item.stat()
        if getuid is not None and info.st_uid != getuid():
            return f"{item} belongs to another user"
        if info.st_mode & 0o022:
            return f"{item} is writable by others (mode {oct(info.st_mode & 0o777)})"
    return None


def _compile_in(compiler: str, flags: list[str], target: Path) -> str | None:
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(tmp) / target.name
        try:
            result = subprocess.run(
                [compiler, *flags, "-o", str(built), *map(str, _SOURCES), "-lm"],
                capture_output=True,
                text=True,
                timeout=BUILD_TIMEOUT_S,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return f"{compiler} did not finish within {BUILD_TIMEOUT_S} s"
        except OSError as error:
            return f"{compiler} could not be run: {error}"
        if result.returncode != 0:
            return f"{compiler} failed ({result.returncode}): {result.stderr.strip()[-2000:]}"
        built.chmod(0o755)  # writable by this user only, whatever the umask (_private)
        sidecar = Path(tmp) / target.with_suffix(".sha256").name
        sidecar.write_text(_checksum(built))
        # atomic renames: concurrent builders never see a partial file; the library is
        # renamed last, so a library without a matching checksum is never trusted
        os.replace(sidecar, target.with_suffix(".sha256"))
        os.replace(built, target)
    return None


def _prune(directory: Path, keep: Path) -> None:
    """Remove libraries of other builds not used for ``PRUNE_AFTER_DAYS`` days."""
    cutoff = time.time() - PRUNE_AFTER_DAYS * 86400
    for path in directory.glob("leaky-*"):
        if path.stem == keep.stem:
            continue
        try:
            if path.stat().st_mtime < cutoff:
                path.unlink()
        except OSError:
            pass


def _plan() -> tuple[str, list[str], Path, str] | NativeStatus:
    """The compiler, flags, cache path and description of this machine's build, or the
    status saying why there is none."""
    if os.environ.get("TORCH_ESN_NATIVE", "1") == "0":
        return NativeStatus(False, "disabled by TORCH_ESN_NATIVE=0")
    command = os.environ.get("CC", "cc")
    compiler = shutil.which(command)
    if compiler is None:
        return NativeStatus(False, f"no C compiler found (looked for {command!r})")
    version = _compiler_version(compiler)
    described = f"{compiler} ({version or 'version unknown'})"
    cpu = _cpu_identity()
    # -ffp-contract=off: no fused multiply-adds, so a vectorised loop and its scalar remainder
    # (the block and the per-element kernels) round every product alike. -fno-trapping-math:
    # the tanh's clamps may become selects (no FP exception flags are read), without which
    # GCC 12 leaves its loops scalar on AVX2 (17 against 9 ns a value on a Zen core, which
    # GCC would also limit to 128-bit vectors: the width is the same arithmetic either way)
    flags = ["-O3", "-fopenmp-simd", "-ffp-contract=off", "-fno-trapping-math"]
    flags += ["-mprefer-vector-width=256"] if platform.machine() in ("x86_64", "AMD64") else []
    flags += ["-shared", "-fPIC"]
    flags += ["-march=native"] if cpu else []
    texts = [path.read_text() for path in (*_SOURCES, *_HEADERS)]
    identity = [*texts, compiler, version or "", *flags]
    identity += [platform.machine()]
    identity += [sys.platform, cpu or ""]
    key = hashlib.sha256("\0".join(identity).encode()).hexdigest()[:16]
    return compiler, flags, _cache_dir() / f"leaky-{key}.so", described


def _build_and_load() -> tuple[ctypes.CDLL | None, NativeStatus]:
    plan = _plan()
    if isinstance(plan, NativeStatus):
        return None, plan
    compiler, flags, target, described = plan
    problem = None
    for attempt in range(2):  # a cached library that fails to load is rebuilt once
        if attempt or not _intact(target):
            problem = _compile(compiler, flags, target)
            if problem is not None:
                return None, NativeStatus(False, problem, compiler=described)
        try:
            untrusted = _private(target)
            if untrusted is not None:
                return None, NativeStatus(
                    False, f"the cached kernel is not loaded: {untrusted}", compiler=described
                )
            library = ctypes.CDLL(str(target))
        except OSError as error:
            problem = f"{target} could not be loaded: {error}"
            continue
        _declare(library)
        try:
            os.utime(target)  # marks it in use for pruning
            _prune(target.parent, target)
        except OSError:
            pass
        return library, NativeStatus(True, "fused kernel built and loaded", str(target), described)
    return None, NativeStatus(False, problem or "unknown failure", compiler=described)


def _declare(library: ctypes.CDLL) -> None:
    for suffix in ("f32", "f64"):
        dense = getattr(library, f"leaky_dense_{suffix}")
        csr = getattr(library, f"leaky_csr_{suffix}")
        block_dense = getattr(library, f"leaky_block_dense_{suffix}")
        block_csr = getattr(library, f"leaky_block_csr_{suffix}")
        dense.restype = csr.restype = block_dense.restype = block_csr.restype = None
        dense.argtypes = [ctypes.c_int64] * 5 + [ctypes.c_void_p] * 9
        csr.argtypes = [ctypes.c_int64] * 5 + [ctypes.c_void_p] * 11
        block_dense.argtypes = [ctypes.c_int64] * 6 + [ctypes.c_void_p] * 13
        block_csr.argtypes = [ctypes.c_int64] * 6 + [ctypes.c_void_p] * 15
        scratch = getattr(library, f"leaky_block_scratch_{suffix}")
        scratch.restype, scratch.argtypes = ctypes.c_int64, [ctypes.c_int64] * 3
    for suffix in ("f32", "f64"):
        advance = getattr(library, f"leaky_advance_{suffix}")
        advance.restype = None
        advance.argtypes = [ctypes.c_int64] * 4 + [ctypes.c_void_p] * 5
    for suffix in ("f32", "f64"):
        for kind, matrices in (("csr", 6), ("dense", 1)):
            candidates = getattr(library, f"leaky_candidates_{kind}_{suffix}")
            candidates.restype = None
            candidates.argtypes = (
                [ctypes.c_int64] * 5
                + [ctypes.c_void_p] * (8 + matrices)
                + [ctypes.c_int64, ctypes.c_void_p]
            )
    for suffix in ("f32", "f64"):
        cholesky = getattr(library, f"cholesky_upper_{suffix}")
        cholesky.restype = None
        cholesky.argtypes = [ctypes.c_int64] * 2 + [ctypes.c_void_p] * 3
    for suffix in ("f32", "f64"):
        forward = getattr(library, f"tuned_forward_csr_{suffix}")
        backward = getattr(library, f"tuned_backward_csr_{suffix}")
        forward.restype = backward.restype = None
        forward.argtypes = [ctypes.c_int64] * 4 + [ctypes.c_void_p] * 10
        backward.argtypes = [ctypes.c_int64] * 5 + [ctypes.c_void_p] * 14
    library.tanh_f64_many.restype = None
    library.tanh_f64_many.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]


def status() -> NativeStatus:
    """Whether gradient-free CPU sequences use the fused kernel, and why (builds it on first
    call)."""
    if os.environ.get("TORCH_ESN_NATIVE", "1") == "0":
        return NativeStatus(False, "disabled by TORCH_ESN_NATIVE=0")
    _loader.load()
    return _loader.status


def available() -> bool:
    """Whether the fused kernel can be used (compiler present, built, not disabled)."""
    if os.environ.get("TORCH_ESN_NATIVE", "1") == "0":
        return False
    return _loader.load() is not None
