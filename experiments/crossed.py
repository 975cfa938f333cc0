"""Is a trial's outcome its reservoir's or its exploration's? A crossed design on a chapter-6
recipe.

    python -m experiments.crossed modified-mountain-car --reservoirs 12 --streams 8 --workers 2

A trial of :mod:`experiments.chapter6` draws two things: its reservoir and the random numbers
of its exploration and tie-breaks (its trainer's streams; both problems start from one fixed
state). Here every pair of R reservoir draws (seeds ``reservoir_seed + r``; for a voting
recipe, an agent's members) and E streams (those of a trial seeded ``stream_seed + e``) is
one trial, R·E trials in all, and the two-way analysis of variance of their scores
(:func:`rl.metrics.two_way_variance`) says how much each factor explains alone and how much
only the pair does. Ch. 4.7's proposal — a vote of reservoirs — presumes that some draws are
good and others not, a row effect. The scores: goals per 1000 steps over the scored segment,
and the settled policy's (1000 / the median goal episode, :func:`rl.metrics.settled_ept`).

The pair (s, s) is the harness's trial seeded s. Use seeds that are not reported (the
harnesses report 0 … 149).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import as_completed

import torch

from rl.metrics import settled_ept, two_way_variance

from .problems import CHAPTER6, build
from .recipes import RECIPES
from .scoring import train_and_score
from .workers import cores, worker_pool


def run_block(
    problem_name: str,
    recipe_name: str,
    reservoir_seeds: list[int],
    stream_seeds: list[int],
    scale: float = 1.0,
    threads: int | None = None,
    env_kwargs: dict | None = None,
) -> dict:
    """Every (reservoir, stream) pair of these seeds as one batch of trials, the whole
    schedule: the pairs (row-major), their goals per 1000 steps over the scored segment and
    their goal episodes' lengths there (``env_kwargs``: the environment's settings)."""
    if threads is not None:
        torch.set_num_threads(threads)
    pairs = [(r, e) for r in reservoir_seeds for e in stream_seeds]
    run = build(
        problem_name,
        RECIPES[problem_name][recipe_name],
        len(pairs),
        seed=stream_seeds[0],
        scale=scale,
        env_kwargs=env_kwargs,
        reservoir_seed=[r for r, _ in pairs],
        stream_seed=[e for _, e in pairs],
    )
    result, _, goal_episodes, seconds = train_and_score(run)
    return dict(pairs=pairs, ept=result.ept.tolist(), goal_episodes=goal_episodes, seconds=seconds)


def analyse(blocks: list[dict]) -> dict:
    """The blocks' trials as (R, E) tables of both scores, and each table's analysis."""
    pairs = [tuple(p) for b in blocks for p in b["pairs"]]
    ept = [v for b in blocks for v in b["ept"]]
    settled = settled_ept([lengths for b in blocks for lengths in b["goal_episodes"]]).tolist()
    rows = sorted({r for r, _ in pairs})
    columns = sorted({e for _, e in pairs})
    if len(pairs) != len(set(pairs)) or len(pairs) != len(rows) * len(columns):
        raise ValueError("the blocks must hold every (reservoir, stream) pair exactly once")
    result = {}
    for name, values in (("ept", ept), ("settled", settled)):
        table = torch.zeros(len(rows), len(columns), dtype=torch.float64)
        for (r, e), v in zip(pairs, values, strict=True):
            table[rows.index(r), columns.index(e)] = v
        try:
            analysis, reason = two_way_variance(table), None
        except ValueError as error:  # e.g. no trial at the goal: nothing to tell apart
            analysis, reason = None, str(error)
        result[name] = dict(table=table.tolist(), analysis=analysis, reason=reason)
    return result


def print_analysis(name: str, entry: dict) -> None:
    table = torch.tensor(entry["table"])
    a = entry["analysis"]
    print(f"{name}: mean {float(table.mean()):.2f} ± {float(table.std()):.2f}")
    if a is None:
        print(f"  no analysis: {entry['reason']}")
        return
    for factor, label in (("rows", "reservoir draw"), ("columns", "exploration stream")):
        f = a[factor]
        print(
            f"  {label:>18}: F = {f['F']:.2f} {f['df']}, p = {f['p']:.2g}, share of the variance "
            f"{f['share']:.0%} (at most {f['share_upper']:.0%} at 95 % confidence)"
        )
    print(f"  {'the pair alone':>18}: share {a['pair']['share']:.0%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(CHAPTER6))
    parser.add_argument("--recipe", default="esn-lr")
    parser.add_argument("--reservoirs", type=int, default=12)
    parser.add_argument("--streams", type=int, default=8)
    parser.add_argument("--reservoir-seed", type=int, default=20_000)
    parser.add_argument("--stream-seed", type=int, default=30_000)
    parser.add_argument(
        "--workers", type=int, default=1, help="processes, a share of the draws each"
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="schedule length as a fraction of the thesis's"
    )
    parser.add_argument(
        "--integrator",
        choices=["rk4", "semi-implicit"],
        default=None,
        help="Acrobot only (default: the environment's, RK4)",
    )
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.integrator is not None and args.problem != "acrobot":
        parser.error("--integrator applies to acrobot only")
    env_kwargs = {} if args.integrator is None else dict(integrator=args.integrator)
    if args.recipe not in RECIPES[args.problem]:
        parser.error(f"--recipe {args.recipe!r}: choose from {list(RECIPES[args.problem])}")
    if args.reservoirs < 2 or args.streams < 2:
        parser.error(
            "--reservoirs and --streams must be at least 2, got "
            f"{args.reservoirs} and {args.streams}"
        )
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    reservoirs = [args.reservoir_seed + r for r in range(args.reservoirs)]
    streams = [args.stream_seed + e for e in range(args.streams)]
    workers = min(args.workers, args.reservoirs)
    shares = [reservoirs[k::workers] for k in range(workers)]  # each worker some draws
    threads = max(1, cores() // workers)
    start = time.perf_counter()
    with worker_pool(workers, max_tasks_per_child=1) as pool:
        futures = [
            pool.submit(
                run_block,
                args.problem,
                args.recipe,
                share,
                streams,
                args.scale,
                threads,
                env_kwargs,
            )
            for share in shares
        ]
        blocks = [f.result() for f in as_completed(futures)]
    result = analyse(blocks)
    print(
        f"{args.problem}, {args.recipe}: {args.reservoirs} reservoir draws × {args.streams} "
        f"exploration streams, {time.perf_counter() - start:.0f} s"
    )
    print_analysis("goals per 1000 steps", result["ept"])
    print_analysis("settled policy (1000 / median goal episode)", result["settled"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), blocks=blocks, **result), f, indent=1)


if __name__ == "__main__":
    main()
