"""Chapter 5: Mountain Car seen through its position only, learned by an ESN (ESN_lr),
beside the full-state lookup table and the value-iteration optimum.

    python examples/mountain_car.py                 # quick: 30 trials, 31k steps (~1 min)
    python examples/mountain_car.py --full          # schedules 31k…155k, 150-trial ESN_lr

Every trial is independent (its own environment, reservoir and random streams, seeded
``seed + trial``) and all trials run as one batched program. Performance is the thesis's:
goals per 1000 steps (EPT), each trial summarised by the mean of its final five records,
and reported as a fraction of the optimum of the same dynamics (``rl.optimal``).

Critics: ``table`` (SARSA, α = 0.5, γ = 1, greedy on its optimistic Q₀ = 0, full state
(x, ẋ)); ``esn-lr`` (Algorithm 3: N = 100, input (x, a, 0.2), features [u, x, u², x²],
horizon 20, refit every 1000 steps on a 50k-step window, ESN ε schedule). ``--hold`` holds
each random action for U{1…hold} steps, the exploration that lets the ESN find the goal at
all (SPEC §3); ``--hold 1`` is the thesis's per-step exploration. The NN critics
``nn25``/``nn50`` (SARSA with TD backprop, full state, rates 0.05 / 0.001, NN ε schedule,
random steps not trained on, γ = ``--nn-gamma``) and ``nn-2frame`` (the same network fed
(x_t, x_{t−1}, a): position only, the fair non-Markovian baseline) run with ``--critic``;
they are implemented but untuned and not yet part of ``--full``. ESN_td is not implemented.
"""

from __future__ import annotations

import argparse
import json
import time

from torch.utils.tensorboard import SummaryWriter

from rl.critics import ESNCritic, FNNCritic, TableCritic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.optimal import mountain_car_optimum
from rl.schedules import ESN_EPSILON, NN_EPSILON, PiecewiseConstant, StagedSchedule
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer

THESIS = {  # SPEC §6, Tables 5.1 / 5.2 at the 155k schedule: (mean, std, max) EPT
    "table": (49.9, 3.1, 56.5),
    "nn25": (27.9, 8.2, 35.8),
    "nn50": (30.1, 3.2, 36.1),
    "nn-2frame": ("—", "—", "—"),
    "esn-lr": (29.0, 12.3, 42.6),
}
CRITICS = ["table", "nn25", "nn50", "nn-2frame", "esn-lr"]


def run_critic(name, trials, repeats, args, writer):
    if name == "table":
        schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)  # only its length is used
        env = MountainCar(trials, seed=args.seed, observe="full", device=args.device)
        greedy = Exploration(PiecewiseConstant((0.0,), ()))
        trainer = SarsaTrainer(
            env,
            TableCritic(trials).to(args.device),
            greedy,
            rate=0.5,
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
            seed=args.seed,
        ).to(args.device)
        exploration = Exploration(schedule.as_piecewise(), hold=args.hold)
        trainer = SarsaTrainer(
            env,
            critic,
            exploration,
            rate=1.0,
            gamma=args.nn_gamma,
            skip_random=True,
            seed=args.seed,
            writer=writer,
        )
    else:
        schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)
        env = MountainCar(trials, seed=args.seed, device=args.device)
        critic = ESNCritic(trials, 100, seed=args.seed, device=args.device)
        exploration = Exploration(schedule.as_piecewise(), hold=args.hold)
        trainer = FiniteHorizonTrainer(
            env,
            critic,
            exploration,
            horizon=20,
            window=50_000,
            fit_every=1000,
            ridge=args.ridge,
            seed=args.seed,
            writer=writer,
        )
    start = time.perf_counter()
    records = trainer.run(schedule.total_steps, schedule.restarts())
    return final_five(records), time.perf_counter() - start, schedule.total_steps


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
        help="n = 1…5 for every critic, then 150 ESN_lr trials at n = 5",
    )
    parser.add_argument("--hold", type=int, default=10)
    parser.add_argument("--ridge", type=float, default=0.0)
    parser.add_argument(
        "--nn-gamma",
        type=float,
        default=0.99,
        help="γ for the networks' TD targets (not stated in the thesis)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--logdir", default="runs/mountain_car")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    critics = CRITICS if "all" in args.critic else args.critic
    repeats = args.repeats or ([1, 2, 3, 4, 5] if args.full else [1])

    optimum = mountain_car_optimum(300)
    print(
        f"value-iteration optimum (300×300 grid): {optimum.mean_steps:.2f} steps to goal, "
        f"EPT {optimum.escapes_per_1000_steps:.1f}"
    )
    runs = [(c, args.trials, n) for n in repeats for c in critics]
    if args.full and "esn-lr" in critics:
        runs.append(("esn-lr", 150, 5))

    print(
        f"\n{'critic':>8} {'trials':>6} {'steps':>7} {'mean EPT':>15} {'max':>6} "
        f"{'mean/opt':>8} {'max/opt':>7} {'time (s)':>8}   thesis @155k mean (max)"
    )
    results = []
    for name, trials, n in runs:
        writer = SummaryWriter(f"{args.logdir}/{name}_n{n}_trials{trials}")
        ept, seconds, steps = run_critic(name, trials, n, args, writer)
        writer.close()
        mean, std, best = float(ept.mean()), float(ept.std()), float(ept.max())
        opt = optimum.escapes_per_1000_steps
        thesis = THESIS[name]
        print(
            f"{name:>8} {trials:>6} {steps:>7} {mean:>8.1f} ± {std:<4.1f} {best:>6.1f} "
            f"{mean / opt:>8.2f} {best / opt:>7.2f} {seconds:>8.1f}   "
            f"{thesis[0]} ± {thesis[1]} ({thesis[2]})"
        )
        results.append(
            dict(
                critic=name,
                trials=trials,
                schedule_steps=steps,
                repeats=n,
                final_five_ept=ept.tolist(),
                mean=mean,
                std=std,
                max=best,
                optimum_ept=opt,
                seconds=seconds,
            )
        )
    print(
        f"\nThe thesis's table reaches {THESIS['table'][0]} EPT, above this simulator's "
        "optimum: its dynamics differed in an unstated way (SPEC §3), so compare fractions."
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), optimum=vars(optimum), results=results), f, indent=2)


if __name__ == "__main__":
    main()
