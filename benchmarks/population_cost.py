"""What a voting population costs: the wall time of agents of one ESN_lr critic against
agents of P voting critics, the same number of agents and steps, in one process, one
thread, one after the other (issue 16's cost target: a P = 10 agent ≤ 3× one critic).

    python -m benchmarks.population_cost modified-mountain-car --agents 15 --steps 4000
    python -m benchmarks.population_cost acrobot --single esn-lr --population esn-lr-vote10

Both runs start at step 0 of the problem's schedule (exploration, shaping and refits as in
the full run). Only the ratio means anything beyond this machine.
"""

from __future__ import annotations

import argparse
import time

import torch

from experiments.problems import CHAPTER6, build
from experiments.recipes import RECIPES


def seconds(problem: str, recipe: str, agents: int, steps: int) -> float:
    run = build(problem, RECIPES[problem][recipe], agents, seed=0)
    start = time.perf_counter()
    run.trainer.run(steps, (), run.shaping)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(CHAPTER6))
    parser.add_argument("--single", default="esn-lr")
    parser.add_argument("--population", default="esn-lr-vote10")
    parser.add_argument("--agents", type=int, default=15)
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    single = seconds(args.problem, args.single, args.agents, args.steps)
    population = seconds(args.problem, args.population, args.agents, args.steps)
    print(
        f"{args.problem}, {args.agents} agents × {args.steps} steps: {args.single} "
        f"{single:.1f} s, {args.population} {population:.1f} s — {population / single:.2f}×"
    )


if __name__ == "__main__":
    main()
