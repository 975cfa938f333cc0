"""The in-place Cholesky factorisation the ridge solves use: LAPACK's ``potrf`` from torch's
own CPU library, called over a batch by the fused kernel library's loop."""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import torch

from .build import _loader

_potrf: dict[str, int | None] = {}


def _lapack_potrf(prefix: str) -> int | None:
    """The address of LAPACK's ``{prefix}potrf_`` in torch's own CPU library (MKL's, in the
    x86 builds), or None where that library does not export it."""
    if prefix not in _potrf:
        _potrf[prefix] = None
        folder = Path(torch.__file__).parent / "lib"
        for path in sorted(folder.glob("libtorch_cpu.*")):
            try:
                routine = getattr(ctypes.CDLL(str(path)), f"{prefix}potrf_")
            except (OSError, AttributeError):
                continue
            _potrf[prefix] = ctypes.cast(routine, ctypes.c_void_p).value
            break
    return _potrf[prefix]


def cholesky_upper(system: torch.Tensor) -> torch.Tensor | None:
    """Factor a batch of symmetric positive definite systems in place, from their upper
    triangles, with the LAPACK routine (and so the rounding) of ``torch.linalg.cholesky``:
    afterwards ``system.mT`` holds in its lower triangle the factor L that
    ``torch.linalg.cholesky_ex(system.mT)`` returns, bit for bit, and the strictly lower
    triangle of ``system`` is left as it was. Saves that call's copy of the systems and its
    zeroing of the other triangle (an O(n²) pass each, per instance).

    Args:
        system: (E, n, n) contiguous float32 or float64 CPU tensor.

    Returns:
        LAPACK's info per system, (E,) int32 (0: factored; k > 0: the leading minor of
        order k is not positive definite), or None, with ``system`` untouched, where this
        path is not available (no kernel, no LAPACK routine in torch's library, or a tensor
        it does not take).
    """
    library = _loader.load() if os.environ.get("TORCH_ESN_NATIVE", "1") != "0" else None
    if (
        library is None
        or system.dim() != 3
        or system.shape[-1] != system.shape[-2]
        or system.device.type != "cpu"
        or system.dtype not in (torch.float32, torch.float64)
        or not system.is_contiguous()
        or system.requires_grad
        or system.shape[-1] >= 2**31
    ):
        return None
    prefix, suffix = ("d", "f64") if system.dtype == torch.float64 else ("s", "f32")
    potrf = _lapack_potrf(prefix)
    if potrf is None:
        return None
    E, n, _ = system.shape
    info = torch.zeros(E, dtype=torch.int32)
    if E and n:
        getattr(library, f"cholesky_upper_{suffix}")(
            E, n, system.data_ptr(), info.data_ptr(), potrf
        )
    return info
