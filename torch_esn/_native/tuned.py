"""The tuned recurrence's forward and backward passes on the fused kernel (``tuned.c``):
what :mod:`torch_esn.tune.recurrence` runs for CSR bases on CPU tensors of float32/64."""

from __future__ import annotations

import torch

from . import _library, _workers


def usable(*tensors: torch.Tensor) -> bool:
    """Whether the kernel can take these tensors (CPU, one float dtype) and is built."""
    from .build import available

    dtype = tensors[0].dtype
    return (
        dtype in (torch.float32, torch.float64)
        and all(t.device.type == "cpu" and t.dtype == dtype for t in tensors)
        and available()
    )


def _run(kernel, E: int, leading: list[int], pointers: list[int]) -> None:
    workers = max(1, min(E, torch.get_num_threads()))
    if workers == 1:
        kernel(0, E, *leading, *pointers)
        return
    bounds = [E * w // workers for w in range(workers + 1)]
    jobs = [
        _workers(workers).submit(kernel, bounds[w], bounds[w + 1], *leading, *pointers)
        for w in range(workers)
    ]
    for job in jobs:
        job.result()


def _suffix(t: torch.Tensor) -> str:
    return "f32" if t.dtype == torch.float32 else "f64"


def forward(drive, csr, radius, retention, leak, h0):
    """States and tanh values (E, T, N) each, for drives (E, T, N), the basis' CSR form
    (:class:`~torch_esn.csr.CSR`), coefficients (E,) or (E, 1) and h0 (E, N)."""
    E, T, N = drive.shape
    drive, h0 = drive.contiguous(), h0.contiguous()
    coefficients = [c.reshape(-1).contiguous() for c in (radius, retention, leak)]
    states, squashed = torch.empty_like(drive), torch.empty_like(drive)
    arrays = [drive, csr.instance_row_pointers(N), csr.columns, csr.values.contiguous()]
    arrays += [*coefficients, h0, states, squashed]
    kernel = getattr(_library(), f"tuned_forward_csr_{_suffix(drive)}")
    _run(kernel, E, [T, N], [a.data_ptr() for a in arrays])
    return states, squashed


def backward(csr_t, radius, retention, leak, h0, states, squashed, grad, truncation):
    """(δ (E, T, N), sums (E, 3) of the radius', retention's and leak's gradients, ∂L/∂h0
    (E, N)) for the transposed basis' CSR form and the forward's states and tanh values."""
    E, T, N = states.shape
    grad = grad.contiguous()
    delta = torch.empty_like(states)
    sums = states.new_empty(E, 3)
    carry, scratch = states.new_empty(E, N), states.new_empty(E, N)
    arrays = [csr_t.instance_row_pointers(N), csr_t.columns, csr_t.values.contiguous()]
    arrays += [c.reshape(-1).contiguous() for c in (radius, retention, leak)]
    arrays += [h0.contiguous(), states, squashed, grad, delta, sums, carry, scratch]
    kernel = getattr(_library(), f"tuned_backward_csr_{_suffix(states)}")
    _run(kernel, E, [T, N, truncation or 0], [a.data_ptr() for a in arrays])
    return delta, sums, carry
