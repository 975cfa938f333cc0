"""Where a chapter-6 trainer's time goes: the median wall time of a refit and of the 999
steps between refits, in one process on one thread, from a given step of the schedule on.

    THP_MEM_ALLOC_ENABLE=1 python -m benchmarks.refit_and_step modified-mountain-car --trials 75
    python -m benchmarks.refit_and_step acrobot --trials 75 --at 20000 --refits 3

Run it once with and once without ``THP_MEM_ALLOC_ENABLE=1`` (torch reads it at the first
allocation, so it must be set before Python starts) to see what huge pages save, or before
and after a change, in the same hour: only ratios between such runs compare.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from experiments import chapter6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(chapter6.PROBLEMS))
    parser.add_argument("--recipe", default="esn-lr")
    parser.add_argument("--trials", type=int, default=75)
    parser.add_argument("--at", type=int, default=20_000, help="measure from this step on")
    parser.add_argument("--refits", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    recipe = chapter6.RECIPES[args.problem][args.recipe]
    run = chapter6.build(args.problem, recipe, args.trials, seed=0)
    trainer, shaping = run.trainer, run.problem.shaping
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
    huge = os.environ.get("THP_MEM_ALLOC_ENABLE", "0")
    print(
        f"{args.problem}, {args.recipe}, {args.trials} trials from step {start}, "
        f"THP_MEM_ALLOC_ENABLE={huge}: refit median {statistics.median(refits):.3f} s "
        f"(min {min(refits):.3f}); {every - 1} steps median {statistics.median(steps):.3f} s "
        f"(min {min(steps):.3f})"
    )


if __name__ == "__main__":
    main()
