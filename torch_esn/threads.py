"""Thread counts for per-step loops.

torch runs a BLAS call or a large element-wise op on all its intra-op threads. In a
per-step loop (a closed loop, an RL trainer) each op is small, the threads mostly wait on
each other, and when another process occupies a core one of them is descheduled and every
op waits for it. Measured on this project's 2-core machine beside one busy process: a
30-trial Mountain Car run took 38 s on two threads and 3.3 s on one (150 trials: 81 s and
12 s); on an idle machine two threads were 10–25 % faster. Per-step loops in this library
therefore run single-threaded by default (:func:`threads`; each takes a thread argument),
and their periodic large operations (readout fits) use torch's thread count.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch

from . import checks


@contextmanager
def threads(count: int | None):
    """Run the block with torch using ``count`` intra-op threads (``None``: unchanged), and
    restore the previous count afterwards. The setting is process-wide: torch work in other
    Python threads uses it meanwhile."""
    if count is None:
        yield
        return
    count = checks.positive_int("count", count)
    previous = torch.get_num_threads()
    if count == previous:
        yield
        return
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
