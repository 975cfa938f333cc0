"""Optional fused CPU kernel for running the reservoir over a whole sequence.

The pure-torch path (one ``baddbmm``, one ``tanh`` and one blend per time step) pays torch's
per-operator dispatch cost, several microseconds, at every step: for small reservoirs that
overhead, not arithmetic, bounds the throughput. This package compiles a small plain-C kernel
(``leaky.c``) that runs the whole recurrence in one call, over dense or CSR weights (and,
for float32 single steps and candidate steps, the update's blend and tanh). It is
used only where it gives the same answer as the torch path (to rounding): CPU tensors of
float32/float64 when no gradient is required.

The kernel is compiled once (:mod:`.build`) with the system C compiler (``$CC`` or
``cc``) into a cache folder (``$TORCH_ESN_CACHE`` or ``~/.cache/torch_esn``) and loaded
with :mod:`ctypes`. The
library's name carries a hash of the source, compiler, compiler version, flags and CPU, and a
checksum file beside it guards against truncated or corrupt copies (which are rebuilt). A
failed build warns once with the compiler's message; :func:`status` says which path runs and
why. ``TORCH_ESN_NATIVE=0`` turns the kernel off. ctypes releases the GIL during the call, so
batch elements are split across a persistent pool of threads.
"""

from __future__ import annotations

import ctypes
import math
import threading
from concurrent.futures import ThreadPoolExecutor

import torch

from .build import NativeStatus, _loader, available, status
from .cholesky import cholesky_upper

__all__ = [
    "NativeStatus",
    "available",
    "cholesky_upper",
    "leaky_advance",
    "leaky_pooled",
    "leaky_sequence",
    "runs_blocks",
    "status",
]

# From this many batch elements per instance the block kernels run them together; a block's
# two state buffers take at most this many bytes (they should stay in the L2 cache).
BLOCK_MIN_ELEMENTS = 4
BLOCK_BYTES = 256 * 1024
# the elements whose sums the block kernels keep in registers (COLUMNS in block.c)
BLOCK_COLUMNS = 32

_pool_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def _workers(count: int) -> ThreadPoolExecutor:
    """A persistent pool with at least ``count`` threads."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < count:
            if _pool is not None:
                _pool.shutdown(wait=True)
            _pool, _pool_size = ThreadPoolExecutor(count, thread_name_prefix="torch_esn"), count
        return _pool


def _library() -> ctypes.CDLL:
    """The loaded kernel library, or a RuntimeError saying why there is none."""
    library = _loader.load()
    if library is None:
        raise RuntimeError(f"the torch_esn native kernel is not available: {status().reason}")
    return library


def _recurrent_arrays(weight: torch.Tensor, csr, hidden_size: int) -> list[torch.Tensor]:
    """The recurrent weights as the kernels take them: dense (E, N, N), or CSR per-instance
    row pointers, columns and values."""
    if csr is None:
        return [weight.contiguous()]
    return [csr.instance_row_pointers(hidden_size), csr.columns, csr.values.contiguous()]


def leaky_sequence(
    x: torch.Tensor,
    input_weight: torch.Tensor,
    bias: torch.Tensor,
    weight: torch.Tensor,
    csr,
    retention: torch.Tensor,
    leak_rate: torch.Tensor,
    h0: torch.Tensor,
    *,
    last_only: bool = False,
) -> torch.Tensor:
    """Run ``h_t = r h_{t−1} + λ tanh(bias + V x_t + W h_{t−1})`` for all t.

    Args:
        x: (B, T, K) inputs (the input and any fed-back output, concatenated).
        input_weight: (E, N, K) input weights V; bias: (E, N) constant drive.
        weight: (E, N, N) recurrent weights; batch element b uses instance b // (B / E).
        csr: the weights' :class:`~torch_esn.operator.CSR` form, to run the sparse kernel,
            or None for the dense one.
        retention, leak_rate: (E,) per-instance coefficients r and λ.
        h0: (B, N) initial state.
        last_only: return only h_T (B, N), never storing the others; needs
            :func:`runs_blocks` (B, E).

    Returns:
        (B, T, N) states (or (B, N) with ``last_only``), in the dtype of ``x`` (float32 or
        float64, CPU).
    """
    library = _library()
    suffix = "f32" if x.dtype == torch.float32 else "f64"
    B, T, K = x.shape
    E, N, _ = weight.shape
    if B % E:
        raise ValueError(f"the batch of {B} is not a multiple of the {E} instances")
    if T == 0:
        return h0.clone() if last_only else x.new_empty(B, 0, N)
    head = [t.contiguous() for t in (x, input_weight, bias)]
    tail = [t.contiguous() for t in (retention, leak_rate, h0)]
    blocks = runs_blocks(B, E)
    if last_only and not blocks:
        raise ValueError(
            f"last_only needs at least {BLOCK_MIN_ELEMENTS} batch elements per instance, "
            f"got {B} for {E} instances"
        )
    out = x.new_empty(B, N) if last_only else x.new_empty(B, T, N)
    middle = _recurrent_arrays(weight, csr, N)
    if blocks:
        steps = (torch.full((B,), T, dtype=torch.int64), None)
        outputs = (None, out, None) if last_only else (out, None, None)
        _block_sequence(library, suffix, (B, T, N, K, E), head, middle, tail, steps, outputs)
        return out
    kernel = getattr(library, f"leaky_{'dense' if csr is None else 'csr'}_{suffix}")
    workers = max(1, min(B, torch.get_num_threads()))
    instance = torch.arange(B) // (B // E)
    pointers = [t.data_ptr() for t in (head[0], instance, head[1], head[2], *middle, *tail, out)]
    if workers == 1:
        kernel(0, B, T, N, K, *pointers)
        return out
    bounds = [B * w // workers for w in range(workers + 1)]
    pool = _workers(workers)
    jobs = [
        pool.submit(kernel, bounds[w], bounds[w + 1], T, N, K, *pointers) for w in range(workers)
    ]
    for job in jobs:
        job.result()
    return out


def leaky_pooled(
    x: torch.Tensor,
    input_weight: torch.Tensor,
    bias: torch.Tensor,
    weight: torch.Tensor,
    csr,
    retention: torch.Tensor,
    leak_rate: torch.Tensor,
    h0: torch.Tensor,
    lengths: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The sum and the last of each sequence's states, run to its own length, never storing
    the (B, T, N) states: :func:`leaky_sequence`'s recurrence on the block kernels, each
    instance's sequences run longest first so that the finished ones cost no steps.

    Args:
        x, input_weight, bias, weight, csr, retention, leak_rate, h0: as
            :func:`leaky_sequence` (B = k·E with k ≥ :data:`BLOCK_MIN_ELEMENTS`); h0 None
            for zeros.
        lengths: (B,) int64 in [1, T]: sequence b's states are h_1 … h_{lengths[b]}.

    Returns:
        ``(sum, last)``: (B, N) each, Σ_{t ≤ lengths[b]} h_t and h_{lengths[b]}, in the dtype
        of ``x``. With CSR weights every state is bit for bit the one
        :func:`leaky_sequence` computes.
    """
    library = _library()
    suffix = "f32" if x.dtype == torch.float32 else "f64"
    B, T, K = x.shape
    E, N, _ = weight.shape
    if not runs_blocks(B, E) or B % E:
        raise ValueError(
            f"leaky_pooled needs a multiple of the {E} instances with at least "
            f"{BLOCK_MIN_ELEMENTS} batch elements each, got {B}"
        )
    if (
        not isinstance(lengths, torch.Tensor)
        or lengths.dtype != torch.int64
        or lengths.shape != (B,)
        or bool(((lengths < 1) | (lengths > T)).any())
    ):
        raise ValueError(f"lengths must be a ({B},) int64 tensor of values in [1, {T}]")
    k = B // E
    order = lengths.contiguous().view(E, k).argsort(dim=1, descending=True, stable=True)
    order = (order + k * torch.arange(E)[:, None]).reshape(-1)  # longest first per instance
    head = [x.contiguous(), input_weight.contiguous(), bias.contiguous()]
    tail = [retention.contiguous(), leak_rate.contiguous(), None if h0 is None else h0.contiguous()]
    total, last = x.new_empty(B, N), x.new_empty(B, N)
    middle = _recurrent_arrays(weight, csr, N)
    steps = (lengths[order], order)  # the kernel reads and writes row order[b] as element b
    outputs = (None, last, total)
    _block_sequence(library, suffix, (B, T, N, K, E), head, middle, tail, steps, outputs)
    return total, last


def leaky_advance(
    h: torch.Tensor | None,
    activation: torch.Tensor,
    retention: torch.Tensor,
    leak_rate: torch.Tensor,
) -> torch.Tensor:
    """One update ``r h + λ tanh(a)`` of summed activations, with the sequence kernels' tanh.

    Args:
        h: (E, k, N) states, or None for ``tanh(a)`` alone (r = 0, λ = 1).
        activation: (E, k, N) or (E, k, C, N): C activations per state (candidate inputs).
        retention, leak_rate: (E,) per-instance r and λ.

    Returns:
        A tensor of ``activation``'s shape and dtype (float32 or float64, CPU).
    """
    library = _library()
    suffix = "f32" if activation.dtype == torch.float32 else "f64"
    E, k, N = activation.shape[0], activation.shape[1], activation.shape[-1]
    C = math.prod(activation.shape[2:-1])  # 1 for (E, k, N)
    act = activation.contiguous()
    out = torch.empty_like(act)
    if out.numel() == 0:  # an empty batch: nothing to compute
        return out
    pointers = [None, None, None]
    if h is not None:
        if h.shape != (E, k, N):
            raise ValueError(f"h must have shape {(E, k, N)}, got {tuple(h.shape)}")
        h, retention, leak_rate = h.contiguous(), retention.contiguous(), leak_rate.contiguous()
        pointers = [h.data_ptr(), retention.data_ptr(), leak_rate.data_ptr()]
    kernel = getattr(library, f"leaky_advance_{suffix}")
    kernel(E, k, C, N, pointers[0], act.data_ptr(), *pointers[1:], out.data_ptr())
    return out


def leaky_candidates(
    h: torch.Tensor,
    u: torch.Tensor,
    input_weight_t: torch.Tensor,
    bias: torch.Tensor,
    weight: torch.Tensor,
    csr,
    retention: torch.Tensor,
    leak_rate: torch.Tensor,
    *,
    out: torch.Tensor | None = None,
    squares: torch.Tensor | None = None,
) -> torch.Tensor:
    """C candidate updates ``r h + λ tanh(bias + V u_c + W h)`` from each state, W h computed
    once per state, in one call: the per-step paths' whole update (one step is C = 1).

    Every sum runs in the order of :func:`leaky_sequence`'s per-element kernel, so with CSR
    weights a candidate is bit for bit the step that kernel takes from the same state.

    Args:
        h: (E, k, N) states; u: (E, k, C, M) inputs, C per state.
        input_weight_t: (E, M, N) input weights transposed, Vᵀ (the drive is computed for
            every unit at once); bias: (E, N) constant drive.
        weight: (E, N, N) recurrent weights; csr: their :class:`~torch_esn.operator.CSR`
            form, to take the sparse kernel (on its sliced rows, ``CSR.sliced``), or None
            for the dense one.
        retention, leak_rate: (E,) per-instance r and λ.
        out: where to write the states, an (E, k, C, N) tensor of ``u``'s dtype whose rows
            are contiguous and evenly spaced (e.g. columns of a wider feature matrix);
            allocated when None.
        squares: where to write the states' squares, laid out as ``out``; none when None.

    Returns:
        ``out``: (E, k, C, N) in the dtype of ``u`` (float32 or float64, CPU).
    """
    library = _library()
    E, k, C, M = u.shape
    N = weight.shape[-1]
    if h.shape != (E, k, N):
        raise ValueError(f"h must have shape {(E, k, N)}, got {tuple(h.shape)}")
    if input_weight_t.shape != (E, M, N):
        raise ValueError(
            f"input_weight_t must have shape {(E, M, N)}, got {tuple(input_weight_t.shape)}"
        )
    suffix = "f32" if u.dtype == torch.float32 else "f64"
    head = [t.contiguous() for t in (h, u, input_weight_t, bias)]
    tail = [t.contiguous() for t in (retention, leak_rate)]
    middle = [weight.contiguous()] if csr is None else list(csr.sliced(N))
    out = u.new_empty(E, k, C, N) if out is None else out
    stride = _row_stride("out", out, (E, k, C, N), u.dtype)
    if squares is not None and _row_stride("squares", squares, out.shape, u.dtype) != stride:
        raise ValueError(
            f"squares must be laid out as out (strides {out.stride()}), got {squares.stride()}"
        )
    drive = u.new_empty(N)  # the kernel's scratch
    kernel = getattr(library, f"leaky_candidates_{'dense' if csr is None else 'csr'}_{suffix}")
    pointers = [t.data_ptr() for t in (*head, *middle, *tail, out, drive)]
    kernel(E, k, C, N, M, *pointers, stride, None if squares is None else squares.data_ptr())
    return out


def _row_stride(name: str, tensor: torch.Tensor, shape, dtype) -> int:
    """The spacing of the rows of an (E, k, C, N) output the kernel writes into: its rows
    must be contiguous and evenly spaced (stride ≥ N), in ``dtype`` on the CPU."""
    if not isinstance(tensor, torch.Tensor) or tuple(tensor.shape) != tuple(shape):
        got = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {got}")
    if tensor.dtype != dtype or tensor.device.type != "cpu":
        raise ValueError(
            f"{name} must be a CPU tensor of {dtype}, got {tensor.dtype} on {tensor.device}"
        )
    _, k, C, N = shape
    if tensor.numel() == 0:  # nothing is written
        return N
    # the row stride, read off the outermost of the row dimensions that is not a singleton
    rows = next((tensor.stride(d) // n for d, n in ((2, 1), (1, C), (0, k * C)) if shape[d] > 1), N)
    expected = (k * C * rows, C * rows, rows, 1)
    evenly = all(s == x for s, x, n in zip(tensor.stride(), expected, shape, strict=True) if n > 1)
    if not evenly or rows < N:
        raise ValueError(
            f"{name} must have contiguous, evenly spaced rows (strides {expected} for some "
            f"row stride ≥ {N}), got strides {tensor.stride()}"
        )
    return rows


def runs_blocks(batch: int, instances: int) -> bool:
    """Whether a batch of ``batch`` elements over ``instances`` runs on the block kernels.
    With CSR weights both kernels give the same states bit for bit; with dense weights they
    agree to rounding, so a sequence's float64 states may then differ in the last bits
    between a batch with fewer and one with more than ``BLOCK_MIN_ELEMENTS`` per instance."""
    return batch // instances >= BLOCK_MIN_ELEMENTS


def _block_sequence(library, suffix, sizes, head, middle, tail, steps, outputs) -> None:
    """Run the block kernels over the B = k·E elements: each instance's k elements in blocks
    whose two (N, block) state buffers stay in cache (at least one register block,
    ``COLUMNS`` elements), shared out among the workers by their steps. ``steps`` is
    ``(lengths, rows)``: element b runs lengths[b] steps (not increasing within an
    instance's elements) on row rows[b] of the inputs and outputs (b itself where rows is
    None); ``outputs`` are the kernel's ``(out, last, sum)``, each a tensor or None."""
    B, T, N, K, E = sizes
    lengths, rows = steps
    kernel = getattr(library, f"leaky_block_{'dense' if len(middle) == 1 else 'csr'}_{suffix}")
    per_instance = B // E
    element = head[0].element_size()
    width = max(BLOCK_COLUMNS, BLOCK_BYTES // (2 * N * element) // BLOCK_COLUMNS * BLOCK_COLUMNS)
    width = min(per_instance, width)
    blocks = [
        (e, begin, min(begin + width, per_instance))
        for e in range(E)
        for begin in range(0, per_instance, width)
    ]
    count = -(-per_instance // width)  # blocks per instance
    padded = lengths.new_zeros(E, count * width)
    padded[:, :per_instance] = lengths.view(E, per_instance)
    cost = dict(zip(blocks, padded.view(E, count, width).sum(-1).flatten().tolist(), strict=True))
    pointers = [None if t is None else t.data_ptr() for t in (*head, *middle, *tail, lengths)]
    pointers += [None if t is None else t.data_ptr() for t in (rows, *outputs)]
    workers = min(max(1, torch.get_num_threads()), len(blocks))
    shares, loads = [[] for _ in range(workers)], [0] * workers
    for block in sorted(blocks, key=cost.get, reverse=True):  # the largest block first
        w = loads.index(min(loads))  # to the least loaded worker
        shares[w].append(block)
        loads[w] += cost[block]
    size = getattr(library, f"leaky_block_scratch_{suffix}")(N, K, width)

    def run(share):
        scratch = head[0].new_empty(size)
        for e, begin, end in share:
            b = e * per_instance
            kernel(b + begin, b + end, e, T, N, K, *pointers, scratch.data_ptr())

    if workers == 1:
        run(shares[0])
        return
    pool = _workers(workers)
    for job in [pool.submit(run, share) for share in shares]:
        job.result()
