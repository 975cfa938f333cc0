"""Worker processes for the harnesses: a spawn-context pool whose workers allocate large
tensors on transparent huge pages.

A refit every 1000 steps allocates a few fresh 100–250 MB tensors (the block's products,
the padded systems). Above glibc's mmap threshold (32 MB at most) every such allocation is
new memory, so each 4 KB page faults on first touch; on a virtual machine that is most of a
fit's cost. With ``THP_MEM_ALLOC_ENABLE=1`` torch's CPU allocator asks for 2 MB pages
(``madvise(MADV_HUGEPAGE)``) for allocations of 2 MB and more: 512 times fewer faults. The
variable is read once, at a process's first allocation, so it is set here for the workers,
before they start; set it to 0 to opt out. Results are bit for bit the same either way.
Measured (one core, 75 Modified Mountain Car trials of ESN_lr): a fit 1.67 → 0.97 s.

The workers' glibc malloc also gets a fixed mmap threshold of 1 MB
(``MALLOC_MMAP_THRESHOLD_``). Left to itself, glibc raises the threshold each time a mapped
chunk is freed (up to 32 MB); the allocations below it then come from the heap, whose freed
chunks of ever-changing sizes fragment it and are not returned to the system. Measured
(Acrobot, ESN_lr, 18 trials, half the schedule, one process): peak RSS 2.01 → 1.23 GB,
the same results bit for bit and the same speed (269 against 276 s, side by side); over the
whole schedule 18 trials peak at 1.24 GB, where shards of 18–19 had reached 3.6 GB.
Set either variable before calling :func:`worker_pool` to override it.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

HUGE_PAGES = "THP_MEM_ALLOC_ENABLE"
MMAP_THRESHOLD = "MALLOC_MMAP_THRESHOLD_"  # bytes; setting it also stops glibc adjusting it


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def worker_pool(workers: int, **kwargs) -> ProcessPoolExecutor:
    """``ProcessPoolExecutor(workers)`` on the spawn context (a forked torch thread pool can
    hang), its workers on huge pages and a fixed 1 MB mmap threshold unless
    ``THP_MEM_ALLOC_ENABLE`` / ``MALLOC_MMAP_THRESHOLD_`` are already set."""
    os.environ.setdefault(HUGE_PAGES, "1")  # inherited by the spawned workers
    os.environ.setdefault(MMAP_THRESHOLD, str(2**20))
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), **kwargs)
