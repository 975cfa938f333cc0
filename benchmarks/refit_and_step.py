"""Where a chapter-6 trainer's time goes: the median wall time of a refit and of the 999
steps between refits, in one process on one thread, from a given step of the schedule on.

    MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 \
        python -m benchmarks.refit_and_step acrobot --trials 38 --at 21000 --refits 3
    python -m benchmarks.refit_and_step modified-mountain-car --trials 75

The first line runs with the allocator settings the harnesses' workers use
(:mod:`experiments.workers`; glibc reads them when the process starts), the second with the
system's. Compare settings, or the code before and after a change, in the same hour: only
ratios between such runs compare.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from experiments.problems import CHAPTER6, build
from experiments.recipes import RECIPES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(CHAPTER6))
    parser.add_argument("--recipe", default="esn-lr")
    parser.add_argument("--trials", type=int, default=75)
    parser.add_argument("--at", type=int, default=20_000, help="measure from this step on")
    parser.add_argument("--refits", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    recipe = RECIPES[args.problem][args.recipe]
    run = build(args.problem, recipe, args.trials, seed=0)
    trainer, shaping = run.trainer, run.shaping
    every = trainer.fit_every
    start = args.at // every * every
    trainer.run(start + every - 1, (), shaping)  # up to the step before a refit
    refits, steps = [], []
    for i in range(args.refits):
        t = time.perf_counter()
        trainer.run(start + (i + 1) * every, (), shaping)
        refits.append(time.perf_counter() - t)
        t = time.perf_counter()
        trainer.run(start + (i + 2) * every - 1, (), shaping)
        steps.append(time.perf_counter() - t)
    allocator = " ".join(
        f"{name}={os.environ[name]}"
        for name in ("MALLOC_MMAP_MAX_", "MALLOC_TRIM_THRESHOLD_", "THP_MEM_ALLOC_ENABLE")
        if name in os.environ
    )
    print(
        f"{args.problem}, {args.recipe}, {args.trials} trials from step {start}, "
        f"allocator: {allocator or 'the system default'}: "
        f"refit median {statistics.median(refits):.3f} s "
        f"(min {min(refits):.3f}); {every - 1} steps median {statistics.median(steps):.3f} s "
        f"(min {min(steps):.3f})"
    )


if __name__ == "__main__":
    main()
