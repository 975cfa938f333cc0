"""Worker processes for the harnesses: a spawn-context pool whose workers keep the memory
they free for their next allocations.

A refit every 1000 steps allocates a few fresh 100–250 MB tensors (the block's products,
the padded systems). glibc serves any allocation above its mmap threshold (32 MB at most)
with new memory, whose 4 KB pages fault on first touch and are returned when freed: every
refit faults its temporaries in again, and on a virtual machine that costs about as much
as the arithmetic. The workers start with glibc's mmap off (``MALLOC_MMAP_MAX_=0``) and a
trim threshold of 16 GB (``MALLOC_TRIM_THRESHOLD_``): every allocation comes from the heap,
and freed memory stays there for the next refit's temporaries of the same sizes. Measured
(one core, 38 Acrobot trials of ESN_lr at step 21k, ``benchmarks.refit_and_step``): a refit
1.57 s with a fixed 1 MB mmap threshold, **1.21 s** with the heap (12 → 2 s of system time
over the benchmark); 150 Acrobot trials 1123 s as four shards (4.52 GB for the two largest),
940 s as two (6.88 GB). A heap fragments where long-lived allocations land between a
refit's temporaries, so a packed window (:class:`torch_esn.PackedGram`) reserves its
blocks' memory at its first push: without that, one 38-trial Acrobot shard peaked at 5.6 GB
instead of 2.2 GB. Results are bit for bit the same either way (the allocator
decides where values live, not what they are).

Earlier rounds used torch's huge pages (``THP_MEM_ALLOC_ENABLE=1``: 2 MB pages, 512 times
fewer faults) with a fixed 1 MB mmap threshold: on the machine of this measurement huge
pages make the same refit slower (2.20 s; the kernel compacts memory to find them), and
with the heap there are hardly any faults left to save. Set any of these variables before
calling :func:`worker_pool` to override the defaults.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

# glibc's tunables as environment variables (read when a process starts)
MMAP_MAX = "MALLOC_MMAP_MAX_"  # how many allocations may be mmap'ed at once; 0: none
TRIM_THRESHOLD = "MALLOC_TRIM_THRESHOLD_"  # free memory kept at the heap's top, bytes
HEAP_SETTINGS = {MMAP_MAX: "0", TRIM_THRESHOLD: str(2**34)}


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def worker_pool(workers: int, **kwargs) -> ProcessPoolExecutor:
    """``ProcessPoolExecutor(workers)`` on the spawn context (a forked torch thread pool can
    hang), its workers allocating from the heap only (:data:`HEAP_SETTINGS`, unless the
    caller set those variables)."""
    for name, value in HEAP_SETTINGS.items():
        os.environ.setdefault(name, value)  # inherited by the spawned workers
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), **kwargs)


def gather_over_ranks(run_share, name: str, group=None) -> list:
    """``run_share(rank, world)`` on every rank of an initialised ``torch.distributed``
    process group, and every rank's result on every rank, in rank order
    (``all_gather_object``); ``name`` is the caller's, for the error without a group."""
    import torch.distributed as dist

    if not dist.is_available() or not dist.is_initialized():
        raise RuntimeError(
            f"{name} needs an initialised process group "
            "(torch.distributed.init_process_group, e.g. under torchrun)"
        )
    world, rank = dist.get_world_size(group), dist.get_rank(group)
    gathered: list = [None] * world
    dist.all_gather_object(gathered, run_share(rank, world), group=group)
    return gathered
