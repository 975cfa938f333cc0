"""Optional fused CPU kernel for harvesting reservoir states over a whole sequence.

The pure-torch path (one ``addmm``/``baddbmm``, one ``tanh`` and one ``lerp`` per time step)
pays torch's per-operator dispatch cost, several microseconds, at every step: for small
reservoirs that overhead, not arithmetic, bounds the throughput. This package compiles a
small plain-C kernel (``leaky.c``) that runs the whole recurrence in one call, over dense
or CSR weights, whichever a simple cost model says is faster. It is used only where it
gives the same answer as the torch path (to rounding): on CPU tensors of float32/float64
when no gradient is required (see ``Reservoir.forward``).

The kernel is compiled once with the system C compiler (``$CC`` or ``cc``) into a cache
folder (``$TORCH_ESN_CACHE`` or ``~/.cache/torch_esn``) and loaded with :mod:`ctypes`. With
no compiler, or with ``TORCH_ESN_NATIVE=0``, :func:`available` is False and the torch path is
used. ctypes releases the GIL during the call, so batch elements are split across threads.
"""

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
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

__all__ = ["available", "leaky_sequence"]

_SOURCE = Path(__file__).with_name("leaky.c")
_lock = threading.Lock()
_library: ctypes.CDLL | None = None
_failed = False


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


def _build() -> ctypes.CDLL | None:
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        return None
    cpu = _cpu_identity()
    flags = ["-O3", "-fopenmp-simd", "-shared", "-fPIC", *(["-march=native"] if cpu else [])]
    identity = [_SOURCE.read_text(), compiler, *flags, platform.machine(), sys.platform, cpu or ""]
    key = hashlib.sha256("\0".join(identity).encode()).hexdigest()[:16]
    target = _cache_dir() / f"leaky-{key}.so"
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            built = Path(tmp) / target.name
            result = subprocess.run(
                [compiler, *flags, "-o", str(built), str(_SOURCE), "-lm"],
                capture_output=True,
                text=True,
            )
            if result.returncode != 0:
                return None
            os.replace(built, target)  # atomic: concurrent builders never see a partial file
    library = ctypes.CDLL(str(target))
    for suffix in ("f32", "f64"):
        dense, csr = (
            getattr(library, f"leaky_dense_{suffix}"),
            getattr(library, f"leaky_csr_{suffix}"),
        )
        dense.restype = csr.restype = None
        dense.argtypes = [ctypes.c_int64] * 5 + [ctypes.c_void_p] * 9
        csr.argtypes = [ctypes.c_int64] * 5 + [ctypes.c_void_p] * 11
    return library


def _load() -> ctypes.CDLL | None:
    global _library, _failed
    if _library is None and not _failed:
        with _lock:
            if _library is None and not _failed:
                try:
                    _library = _build()
                except OSError:
                    _library = None
                _failed = _library is None
    return _library


def available() -> bool:
    """Whether the fused kernel can be used (compiler present, not disabled)."""
    if os.environ.get("TORCH_ESN_NATIVE", "1") == "0":
        return False
    return _load() is not None


def _prefer_dense(weight: torch.Tensor, nonzeros: int) -> bool:
    # Measured on an x86-64 core: a vectorised dense row costs ~0.06 ns per entry while the
    # matrix stays in L2 (~0.17 ns beyond), a CSR gather ~0.75 ns per nonzero.
    E, N, _ = weight.shape
    per_entry = 0.06 if N * N * weight.element_size() <= 1 << 20 else 0.17
    return E * N * N * per_entry < 0.75 * nonzeros


def leaky_sequence(
    x: torch.Tensor,
    input_weight: torch.Tensor,
    bias: torch.Tensor,
    weight: torch.Tensor,
    retain: torch.Tensor,
    gain: torch.Tensor,
    h0: torch.Tensor,
) -> torch.Tensor:
    """Run ``h_t = retain * h_{t-1} + gain * tanh(bias + V x_t + W h_{t-1})`` for all t.

    Args:
        x: (B, T, K) inputs (the input and any fed-back output, concatenated).
        input_weight: (E, N, K) input weights V; bias: (E, N) constant drive.
        weight: (E, N, N) recurrent weights; batch element b uses instance b // (B / E).
        retain, gain: (E,) per-instance coefficients.
        h0: (B, N) initial state.

    Returns:
        (B, T, N) states, in the dtype of ``x`` (float32 or float64, CPU).
    """
    library = _load()
    if library is None:
        raise RuntimeError("the torch_esn native kernel is not available")
    suffix = "f32" if x.dtype == torch.float32 else "f64"
    B, T, K = x.shape
    E, N, _ = weight.shape
    head = [t.contiguous() for t in (x, input_weight, bias)]
    tail = [t.contiguous() for t in (retain, gain, h0)]
    instance = torch.arange(B) // (B // E)
    out = x.new_empty(B, T, N)

    nonzero = weight.nonzero()  # row-major order: (instance, row, col)
    if _prefer_dense(weight, nonzero.shape[0]):
        kernel = getattr(library, f"leaky_dense_{suffix}")
        middle = [weight.contiguous()]
    else:
        kernel = getattr(library, f"leaky_csr_{suffix}")
        counts = torch.bincount(nonzero[:, 0] * N + nonzero[:, 1], minlength=E * N)
        offsets = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
        row_ptr = offsets.as_strided((E, N + 1), (N, 1)).contiguous()
        values = weight[nonzero[:, 0], nonzero[:, 1], nonzero[:, 2]].contiguous()
        columns = nonzero[:, 2].to(torch.int32).contiguous()
        middle = [row_ptr, columns, values]
    tensors = [head[0], instance, head[1], head[2], *middle, *tail, out]
    pointers = [t.data_ptr() for t in tensors]

    workers = max(1, min(B, torch.get_num_threads()))
    if workers == 1:
        kernel(0, B, T, N, K, *pointers)
        return out
    bounds = [B * w // workers for w in range(workers + 1)]
    with ThreadPoolExecutor(workers) as pool:
        jobs = [
            pool.submit(kernel, bounds[w], bounds[w + 1], T, N, K, *pointers)
            for w in range(workers)
        ]
        for job in jobs:
            job.result()
    return out
