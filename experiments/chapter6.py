"""Chapter 6's problems and learners as recipes: the Modified Mountain Car and Acrobot, seen
through positions and angles only.

    python -m experiments.chapter6 modified-mountain-car              # ESN_lr, 30 trials
    python -m experiments.chapter6 acrobot --list                     # its recipes
    python -m experiments.chapter6 acrobot --recipe esn-lr esn-lr-thesis --trials 150
    python -m experiments.chapter6 acrobot --integrator semi-implicit --plots figures/
    python -m experiments.chapter6 acrobot --trials 24 --seed 6000 --change window=20000
    torchrun --nproc-per-node 2 -m experiments.chapter6 modified-mountain-car --distributed \
        --trials 150

The problems are :mod:`experiments.problems`' (the environment, the ε schedule, the goal
shaping, the run and its final ε = 0 segment that is scored), the recipes
:data:`experiments.recipes.RECIPES`'; each row (:class:`experiments.rows.Row`) is trained
in worker processes and scored (:mod:`experiments.scoring`): goals per 1000 steps over the
final segment, and steps per goal. Each row also says where its steps per goal went: what
they would be had every goal episode of a trial taken its median length (the policy it
settled on) and its shortest (the best policy it held). While it runs, each shard shows a
progress bar, and ``--logdir`` writes every row's TensorBoard scalars as they come.
"""

from __future__ import annotations

import argparse
import itertools
import json

import torch

from rl.analysis import action_runs
from rl.metrics import compare

from .problems import CHAPTER6
from .recipe import changed, parse_changes
from .recipes import RECIPES, recipe_list
from .rows import Row, run_row_over_ranks, run_rows
from .scoring import EPISODE_CAP, THESIS, Score, yardstick

HEADER = (
    f"{'recipe':>14} {'trials':>6}   steps per goal: {'mean':>7} {'best 10%':>8} {'best':>6}"
    f"   ×minimum: {'mean':>5} {'10%':>5} {'best':>5}  {'episode':>7} {'time (s)':>8} "
    f"{'RSS GB':>6}"
)


def print_row(r: dict, minimum: float) -> None:
    spg = [Score.steps_per_goal(r[k]) for k in ("mean", "best_tenth", "best")]
    episode = "—" if r["best_episode"] is None else r["best_episode"]
    print(
        f"{r['recipe']:>14} {r['trials']:>6}   {'':>15} {spg[0]:>7.1f} {spg[1]:>8.1f} "
        f"{spg[2]:>6.1f}   {'':>9} {spg[0] / minimum:>5.2f} {spg[1] / minimum:>5.2f} "
        f"{spg[2] / minimum:>5.2f}  {episode:>7} {r['seconds']:>8.0f} {r['peak_rss_gb']:>6.2f}",
        flush=True,
    )


def print_settled(r: dict) -> None:
    """Where the row's steps per goal went (:func:`rl.metrics.settled_steps_per_goal`)."""
    settled = r["settled"]
    print(
        f"{r['recipe']}: {Score.steps_per_goal(r['mean']):.1f} steps per goal; had every goal "
        f"episode taken its trial's median length, {settled['median']:.1f}; its shortest, "
        f"{settled['shortest']:.1f}"
    )


def print_selection(r: dict) -> None:
    """How many refits were judged by a greedy episode and kept (:mod:`rl.trainers.selection`)."""
    if r.get("selection") is None:
        return
    kept, rejected = sum(r["selection"]["accepted"]), sum(r["selection"]["rejected"])
    print(
        f"{r['recipe']}: of the refits judged by a greedy episode, {kept} kept and {rejected} "
        f"rejected ({kept / max(1, r['trials']):.1f} and {rejected / max(1, r['trials']):.1f} "
        "per trial)"
    )


def print_greedy_episodes(r: dict, minimum: dict, cap: int) -> None:
    """The best trials' greedy episodes after training: their steps and runs of one action
    (a bang-bang swing-up makes about one per half swing), and the fewest runs of the
    episodes that reached the goal within ``cap`` steps, beside the yardstick's path."""
    found = r["episodes"]
    lengths = torch.tensor(found["lengths"])
    runs = action_runs(torch.tensor(found["actions"]), lengths)
    best = ", ".join(
        f"trial {b} {int(lengths[b])} steps in {int(runs[b])} runs" for b in found["best_trials"]
    )
    reached = lengths < cap
    fewest = ""
    if bool(reached.any()):
        least = runs[reached].min()
        few = lengths[reached & (runs == least)]
        fewest = (
            f"; of the {int(reached.sum())} at the goal, the fewest runs, {int(least)}, in "
            f"{len(few)} ({int(few.min())}–{int(few.max())} steps)"
        )
    path = ""
    if "runs" in minimum:  # a search's path (value iteration has none)
        path = f"; the yardstick's path {minimum['steps']} steps in {minimum['runs']} runs"
    print(f"{r['recipe']}: greedy episodes of the best trials: {best}{fewest}{path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(CHAPTER6))
    parser.add_argument("--recipe", nargs="+", default=["esn-lr"])
    parser.add_argument("--list", action="store_true", help="print the problem's recipes")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="under torchrun: split each row's trials over the ranks (gloo), rank 0 reports "
        "(each rank runs every row in one process: RSS is its peak so far)",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="--distributed: torch threads per rank"
    )
    parser.add_argument(
        "--shards",
        type=int,
        default=None,
        help="split each row's trials into this many processes, --workers at a time "
        "(default: the workers per row); more shards than workers bound the memory",
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="schedule length as a fraction of the thesis's"
    )
    parser.add_argument(
        "--integrator",
        choices=["semi-implicit", "rk4", "explicit"],
        default=None,
        help="Acrobot only (default: the environment's, RK4)",
    )
    parser.add_argument(
        "--change",
        action="append",
        default=[],
        metavar="NAME=VALUE[,NAME=VALUE…]",
        help="change every recipe's exploration hold, trainer setting (window, window_shape "
        "(sliding or exponential), horizon, fit_every, ridge) or reservoir setting "
        "(spectral_radius, input_scale, leak_rate, time_constant, density, input_density, "
        "distribution (binary, uniform or normal)), e.g. --change window=40000; repeatable",
    )
    parser.add_argument("--json", default=None)
    parser.add_argument("--plots", default=None, help="write learning-curve figures here")
    parser.add_argument("--logdir", default=None, help="write TensorBoard scalars here")
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bars"
    )
    args = parser.parse_args()
    if args.list:
        print(recipe_list(args.problem))
        return
    try:
        changes = tuple(parse_changes(args.change).items())
    except ValueError as error:
        parser.error(str(error))
    for name in args.recipe:
        if name not in RECIPES[args.problem]:
            parser.error(f"--recipe {name!r}: choose from {list(RECIPES[args.problem])}")
        try:
            changed(RECIPES[args.problem][name], dict(changes), f"--recipe {name}")
        except ValueError as error:
            parser.error(str(error))
    if args.shards is not None and args.shards < 1:
        parser.error(f"--shards must be at least 1, got {args.shards}")
    if args.integrator is not None and args.problem != "acrobot":
        parser.error("--integrator applies to acrobot only")
    env_kwargs = {} if args.integrator is None else dict(integrator=args.integrator)
    if args.distributed:
        if args.workers != 1 or args.shards is not None:
            parser.error("--distributed splits the trials over the ranks: drop --workers "
                         "and --shards")  # fmt: skip
        import torch.distributed as dist

        dist.init_process_group("gloo")
        if dist.get_rank() != 0:  # the other ranks run their shards; rank 0 reports
            rows = [_row(args, name, changes, env_kwargs) for name in args.recipe]
            for row in rows:
                run_row_over_ranks(row, threads=args.threads)
            dist.destroy_process_group()
            return

    minimum = yardstick(args.problem, env_kwargs)
    thesis = THESIS[args.problem]
    print(f"{args.problem}: minimum {minimum['steps']} steps per goal ({minimum['method']})")
    print(
        f"thesis (its own simulator): mean {thesis['mean']}, best 10 % {thesis['best_tenth']},"
        f" best {thesis['best']} steps per goal\n\n" + HEADER
    )
    rows = [_row(args, name, changes, env_kwargs) for name in args.recipe]
    labels = [row.label for row in rows]
    results = []
    if args.distributed:  # under torchrun: each row's trials split over the ranks
        finished = (run_row_over_ranks(row, threads=args.threads) for row in rows)
    else:
        finished = run_rows(rows, args.workers, args.shards, progress=args.progress)
    for r in finished:
        print_row(r, minimum["steps"])
        results.append(r)
    if args.distributed:
        dist.destroy_process_group()
    results.sort(key=lambda r: labels.index(r["recipe"]))
    for r in results:
        print_settled(r)
        print_selection(r)
    for a, b in itertools.pairwise(results):
        c = compare(torch.tensor(a["ept"]), torch.tensor(b["ept"]))
        print(
            f"{a['recipe']} − {b['recipe']}: {c['difference']:+.2f} goals/1000 steps "
            f"[{c['low']:+.2f}, {c['high']:+.2f}], Mann–Whitney p = {c['mann_whitney_p']:.1e}"
        )
    if args.plots:
        from .plots import learning_curves, policy_figures

        path = learning_curves(
            args.problem,
            results,
            minimum["steps"],
            thesis,
            args.plots,
            suffix="" if args.integrator is None else f"-{args.integrator}",
        )
        print(f"figure: {path}")
        for path in policy_figures(args.problem, results, args.plots):
            print(f"figure: {path}")
        for r in results:
            print_greedy_episodes(r, minimum, EPISODE_CAP[args.problem])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(config=vars(args), minimum=minimum, thesis=thesis, results=results),
                f,
                indent=1,
            )


def _row(args, name: str, changes, env_kwargs) -> Row:
    return Row(
        args.problem,
        name,
        args.trials,
        args.seed,
        env_kwargs,
        args.scale,
        episodes=bool(args.plots),
        changes=changes,
        logdir=args.logdir,
    )


if __name__ == "__main__":
    main()
