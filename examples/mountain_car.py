"""Chapter 5: Mountain Car seen through its position only, learned by an ESN (ESN_lr),
beside the full-state lookup table, the network critics and the value-iteration optimum.

    python examples/mountain_car.py                 # quick: 30 trials, 31k steps (~1 min)
    python examples/mountain_car.py --full          # Tables 5.1/5.2, 150-trial comparison

Every trial is independent (its own environment, reservoir and random streams, seeded
``seed + trial``) and all trials of a row run as one batched program; ``--full`` runs its
rows side by side in ``--workers`` processes (default: one per core), which changes no
figure, only the wall time. Performance is the thesis's:
goals per 1000 steps (EPT), each trial summarised by the mean of its final five records,
and reported as a fraction of the optimum of the same dynamics (``rl.optimal``).

Critics: ``table`` (SARSA, α = ``--table-rate`` = 0.5, γ = 1, greedy on its optimistic
Q₀ = 0, full state (x, ẋ)); ``esn-lr`` (Algorithm 3: N = 100, input (x, a, 0.2),
features [u, x, u², x²], refit every 1000 steps on a 50k-step window, ESN ε schedule);
``esn-td`` (the same reservoir, readout trained by TD-error gradient, rate 0.0005,
γ = 0.9); ``nn25``/``nn50`` (SARSA with TD backprop, full state, rates 0.05 / 0.001, NN ε
schedule, γ = ``--nn-gamma``) and ``nn-2frame`` (the same network fed (x_t, x_{t−1}, a):
position only, the fair non-Markovian baseline).

Exploration and ESN_lr's regression go beyond the thesis by default (each change is
measured in ``benchmarks/mountain_car_ablation.py``): random actions are held for
U{1…``--hold``} steps (the thesis's per-step exploration, ``--hold 1``, essentially never
finds the goal, SPEC §3); the position-only critics (ESN_lr, ESN_td, the two-frame
network) start each episode at rest under x₀ (``--episode-start rest``: the reservoir's rest
state, or x_{t−1} = x_t; the thesis zeroes the echo state); ESN_lr keeps random-action rows
in its fit, uses horizon 60 and ridge 1e-6 on standardised features. The TD learners
(networks, ESN_td) learn with goal shaping in the manner of ch. 6 (``--goal-shaping``: the
goal at x ≥ 0 for the first two stages, x ≥ 0.25 for the next two, the thesis's 0.5 from
then on) and from random-action steps too (``--train-random``; the thesis skips them,
which skips the goals random actions reach). With both, NN₂₅ learns; with neither no
network does, and either alone did not help in a 31k-step screen
(``benchmarks/RESULTS.md``). The literal thesis recipe is
``--hold 1 --episode-start zero --horizon 20 --no-fit-random --ridge 0 --no-standardize
--no-goal-shaping --no-train-random``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import torch
from torch.utils.tensorboard import SummaryWriter

from rl.critics import EPISODE_STARTS, ESNCritic, FNNCritic, TableCritic
from rl.envs import MountainCar
from rl.metrics import compare, final_five
from rl.optimal import mountain_car_optimum
from rl.schedules import (
    ESN_EPSILON,
    MOUNTAIN_CAR_GOALS,
    NN_EPSILON,
    PiecewiseConstant,
    StagedSchedule,
)
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer

THESIS = {  # SPEC §6, Tables 5.1 / 5.2 at the 155k schedule: (mean, std, max) EPT
    "table": (49.9, 3.1, 56.5),
    "nn25": (27.9, 8.2, 35.8),
    "nn50": (30.1, 3.2, 36.1),
    "nn-2frame": ("—", "—", "—"),
    "esn-lr": (29.0, 12.3, 42.6),
    "esn-td": (11.74, 2.75, "—"),  # ch. 5.3.1, 150 trials
}
CRITICS = ["table", "nn25", "nn50", "nn-2frame", "esn-lr", "esn-td"]
TD_LEARNERS = ("nn25", "nn50", "nn-2frame", "esn-td")


def run_critic(name, trials, repeats, args, writer):
    """Train one critic on ``trials`` trials of the 31k·``repeats`` schedule; returns the
    per-trial final-five EPT, the training wall time and the schedule's length."""
    if name == "table":
        schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)  # only its length is used
        env = MountainCar(trials, seed=args.seed, observe="full", device=args.device)
        greedy = Exploration(PiecewiseConstant((0.0,), ()))
        trainer = SarsaTrainer(
            env,
            TableCritic(trials).to(args.device),
            greedy,
            rate=args.table_rate,
            gamma=1.0,
            seed=args.seed,
            writer=writer,
        )
    elif name.startswith("nn"):
        schedule = StagedSchedule(NN_EPSILON, repeats=repeats)
        two_frame = name == "nn-2frame"
        env = MountainCar(
            trials, seed=args.seed, observe="position" if two_frame else "full", device=args.device
        )
        critic = FNNCritic(
            trials,
            25 if name in ("nn25", "nn-2frame") else 50,
            observation_size=1 if two_frame else 2,
            frames=2 if two_frame else 1,
            episode_start=args.episode_start,
            seed=args.seed,
        ).to(args.device)
        exploration = Exploration(schedule.as_piecewise(), hold=args.hold)
        trainer = SarsaTrainer(
            env,
            critic,
            exploration,
            rate=1.0,
            gamma=args.nn_gamma,
            skip_random=not args.train_random,
            seed=args.seed,
            writer=writer,
        )
    else:  # the two ESN critics: one reservoir per trial, position only
        schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)
        env = MountainCar(trials, seed=args.seed, device=args.device)
        critic = ESNCritic(
            trials,
            100,
            episode_start=args.episode_start,
            rest_grid=(env.start_low, env.start_high, 171),  # where episodes start
            seed=args.seed,
            device=args.device,
        )
        exploration = Exploration(schedule.as_piecewise(), hold=args.hold)
        if name == "esn-td":
            trainer = SarsaTrainer(
                env,
                critic,
                exploration,
                rate=0.0005,
                gamma=0.9,
                skip_random=not args.train_random,
                seed=args.seed,
                writer=writer,
            )
        else:
            trainer = FiniteHorizonTrainer(
                env,
                critic,
                exploration,
                horizon=args.horizon,
                window=50_000,
                fit_every=1000,
                ridge=args.ridge,
                standardize=args.standardize,
                fit_random=args.fit_random,
                seed=args.seed,
                writer=writer,
            )
    shaping = {}
    if args.goal_shaping and name in TD_LEARNERS:
        shaping["x_goal"] = StagedSchedule(MOUNTAIN_CAR_GOALS, repeats=repeats)
    start = time.perf_counter()
    records = trainer.run(schedule.total_steps, schedule.restarts(), shaping)
    return final_five(records), time.perf_counter() - start, schedule.total_steps


def run_row(name, trials, n, args, threads=None) -> dict:
    """One row of the table: a critic on one schedule, logged to its own TensorBoard run.
    ``threads`` sets torch's thread count (in a worker process)."""
    if threads is not None:
        torch.set_num_threads(threads)
    writer = SummaryWriter(f"{args.logdir}/{name}_n{n}_trials{trials}")
    ept, seconds, steps = run_critic(name, trials, n, args, writer)
    writer.close()
    return dict(
        critic=name,
        trials=trials,
        schedule_steps=steps,
        repeats=n,
        final_five_ept=ept.tolist(),
        mean=float(ept.mean()),
        std=float(ept.std()),
        max=float(ept.max()),
        seconds=seconds,
    )


def run_rows(runs, args):
    """Yield the rows' results as they finish: in order in this process, or spread over
    ``args.workers`` processes (each with its share of the cores), longest runs first."""
    if args.workers <= 1:
        for run in runs:
            yield run_row(*run, args)
        return
    threads = max(1, _cores() // args.workers)
    longest_first = sorted(runs, key=lambda run: -run[2] * (1 + run[1] / 60))
    context = multiprocessing.get_context("spawn")  # a forked torch thread pool can hang
    with ProcessPoolExecutor(args.workers, mp_context=context) as pool:
        futures = [pool.submit(run_row, *run, args, threads) for run in longest_first]
        for future in as_completed(futures):
            yield future.result()


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def print_row(r, optimum: float) -> None:
    name, mean, best = r["critic"], r["mean"], r["max"]
    thesis = THESIS[name]
    print(
        f"{name:>8} {r['trials']:>6} {r['schedule_steps']:>7} {mean:>8.1f} ± {r['std']:<4.1f} "
        f"{best:>6.1f} {mean / optimum:>8.2f} {best / optimum:>7.2f} {r['seconds']:>8.1f}   "
        f"{thesis[0]} ± {thesis[1]} ({thesis[2]})",
        flush=True,
    )


HEADER = (
    f"{'critic':>8} {'trials':>6} {'steps':>7} {'mean EPT':>15} {'max':>6} "
    f"{'mean/opt':>8} {'max/opt':>7} {'time (s)':>8}   thesis @155k mean (max)"
)


def significance(results) -> None:
    """ESN_lr against NN₅₀ and the two-frame NN on each schedule both ran."""
    by_key = {(r["critic"], r["schedule_steps"], r["trials"]): r for r in results}
    lines = []
    for (critic, steps, trials), r in by_key.items():
        if critic != "esn-lr":
            continue
        for other in ("nn50", "nn-2frame"):
            if (other, steps, trials) in by_key:
                a = torch.tensor(r["final_five_ept"])
                b = torch.tensor(by_key[other, steps, trials]["final_five_ept"])
                c = compare(a, b)
                r.setdefault("versus", {})[other] = c
                lines.append(
                    f"{steps:>7} esn-lr − {other:<9} {c['difference']:+6.1f} EPT "
                    f"[{c['low']:+.1f}, {c['high']:+.1f}]  Welch p = {c['welch_p']:.1e}  "
                    f"Mann–Whitney p = {c['mann_whitney_p']:.1e}"
                )
    if lines:
        print("\nESN_lr against the networks (difference of mean final-five EPT, 95 % CI):")
        print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--critic", choices=[*CRITICS, "all"], nargs="+", default=["table", "esn-lr"]
    )
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument(
        "--repeats",
        type=int,
        nargs="+",
        default=None,
        help="stage repetitions n (schedule of 31k·n steps); quick: 1",
    )
    parser.add_argument(
        "--full",
        action="store_true",
        help="n = 1…5 for every critic, then 150 ESN_lr and ESN_td trials at n = 5",
    )
    parser.add_argument("--table-rate", type=float, default=0.5, help="the table's SARSA α")
    parser.add_argument(
        "--goal-shaping",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the TD learners start with an easier goal (x ≥ 0, then 0.25)",
    )
    parser.add_argument(
        "--episode-start",
        choices=EPISODE_STARTS,
        default="rest",
        help="position-only critics' memory at an episode start: at rest under x₀, or zero",
    )
    parser.add_argument("--hold", type=int, default=5, help="hold random actions U{1..hold}")
    parser.add_argument("--horizon", type=int, default=60, help="ESN_lr horizon h")
    parser.add_argument(
        "--fit-random",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="keep random-action rows in ESN_lr's fit",
    )
    parser.add_argument("--ridge", type=float, default=1e-6, help="ESN_lr ridge λ")
    parser.add_argument(
        "--train-random",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="TD learners (networks, ESN_td) also learn from random-action steps",
    )
    parser.add_argument(
        "--standardize",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="ESN_lr's ridge on standardised features",
    )
    parser.add_argument(
        "--nn-gamma",
        type=float,
        default=0.95,
        help="γ for the networks' TD targets (not stated in the thesis; 0.95 screened best)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes running rows side by side (default: 1, all cores with --full)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--logdir", default="runs/mountain_car")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    critics = CRITICS if "all" in args.critic or args.full else args.critic
    repeats = args.repeats or ([1, 2, 3, 4, 5] if args.full else [1])
    if args.workers is None:
        args.workers = _cores() if args.full else 1
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")

    optimum = mountain_car_optimum(300)
    print(
        f"value-iteration optimum (300×300 grid): {optimum.mean_steps:.2f} steps to goal, "
        f"EPT {optimum.escapes_per_1000_steps:.1f}"
    )
    runs = [(c, args.trials, n) for n in repeats for c in critics if c != "esn-td"]
    if args.full:  # ch. 5.3.1: 150 trials at the 155k schedule
        runs += [("esn-lr", 150, 5), ("esn-td", 150, 5)]
    elif "esn-td" in critics:
        runs += [("esn-td", args.trials, n) for n in repeats]

    print("\n" + HEADER)
    opt = optimum.escapes_per_1000_steps
    results, start = [], time.perf_counter()
    for r in run_rows(runs, args):
        print_row(r, opt)
        results.append(dict(r, optimum_ept=opt))
    if args.workers > 1:  # rows came in the order they finished: the table again, in order
        order = {run: i for i, run in enumerate(runs)}
        results.sort(key=lambda r: order[r["critic"], r["trials"], r["repeats"]])
        print(f"\nin order ({args.workers} workers; times are each row's own):\n" + HEADER)
        for r in results:
            print_row(r, opt)
    total = time.perf_counter() - start
    print(f"\nall rows: {total:.0f} s of wall time ({args.workers} worker(s))")
    significance(results)
    print(
        f"\nThe thesis's table reaches {THESIS['table'][0]} EPT, above this simulator's "
        "optimum: its dynamics differed in an unstated way (SPEC §3), so compare fractions."
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(config=vars(args), optimum=vars(optimum), results=results, seconds=total),
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
