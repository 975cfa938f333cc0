"""Chapter 6.1: the Modified Mountain Car, balanced near the peak for T_goal steps, seen
through the car's position only.

    python examples/modified_mountain_car.py                 # quick: 20 trials, 1/5 schedule
    python examples/modified_mountain_car.py --scale 1 --trials 150   # the thesis's run

The car must hold 0.373 < x < 0.673 for T_goal consecutive steps: a hidden counter on top
of the hidden velocity, so no fixed number of past frames makes the problem Markov. ESN_lr
(thesis Algorithm 3) reads (x, a, b) into 200 leaky-integrator units and fits its readout
on finite-horizon returns (h = 150) every 1000 steps over an exponential window: the older
rows weigh λ = 0.933 less at every refit, 15k rows in all (the thesis slides a 20k-step
window). The goal is
shaped T_goal = 3 → 10 while ε falls 0.8 → 0 (ch. 6.1.3); the final ε = 0 segment at
T_goal = 10 is scored in steps per goal and against the minimum time of the same dynamics
(value iteration with the goal counter as a state).

Beyond the thesis (as in chapter 5): random actions held U{1..10} steps (with U{1..5}, as
on Mountain Car, a quarter of the trials never find the goal), the echo state started at
rest under x₀, random-action rows kept, ridge 1e-6 on standardised features, and
a reservoir of shorter memory and smaller input — spectral radius 0.4, input scale 0.07 and
leak rate Δt / C = 0.4 (the thesis: 0.9, 0.14 and 0.114), chosen by
``experiments.reservoir_screen`` on tuning seeds, and the exponential window (screened on
tuning seeds with ``experiments.chapter6 --change window_shape=… --change window=…``: ahead
of a sliding 40k window, itself ahead of the thesis's 20k).
``python -m experiments.chapter6 modified-mountain-car`` runs the thesis's literal recipe
and the feed-forward baselines beside it.

``--components K`` makes the readout a mixture of K readouts gated on the echo state (ch.
7.3, :class:`rl.critics.MixtureCritic`); ``--vote P`` makes each trial an agent of P
critics that vote (ch. 4.7, :class:`rl.critics.VotingCritic`).
"""

from __future__ import annotations

import argparse

from torch.utils.tensorboard import SummaryWriter

from rl.critics import esn_critic
from rl.envs import ModifiedMountainCar
from rl.optimal import modified_mountain_car_optimum
from rl.schedules import MODIFIED_MOUNTAIN_CAR_EPSILON, MODIFIED_MOUNTAIN_CAR_GOAL_STEPS
from rl.trainers import Exploration, FiniteHorizonTrainer, ProgressPrinter

PROBLEM = "modified-mountain-car"
THESIS = dict(mean=500.0, best_tenth=62.5, best=28.6)  # steps per goal, its own simulator
STEPS, SCORED = 155_000, 15_000  # the run, and its final ε = 0, T_goal = 10 segment


def esn_lr(
    trials: int,
    scale: float,
    seed: int,
    device: str,
    writer=None,
    components=1,
    vote=1,
    select_readouts=False,
):
    """ESN_lr on the position-only Modified Mountain Car: trainer, shaping, steps, scored."""
    env = ModifiedMountainCar(trials, seed=seed, observe="position", device=device)
    x0 = float(env.observation[0, 0])  # every episode starts at (1.572, 0)
    critic = esn_critic(  # an ESN critic per trial, a mixture of readouts, or voters
        trials,
        200,  # N; input (x, a, b = 0.2); features [u, x, u², x²]: 406
        spectral_radius=0.4,  # the thesis's 0.9, 0.14 and C = 0.44 learn worse here
        input_scale=0.07,  # (docs/results.md, the chapter-6 recipes)
        time_constant=0.125,  # leaky integrator of ch. 5.1.3, a = 0.9, Δt = 0.05
        decay=0.9,
        dt=0.05,
        episode_start="rest",  # the echo state starts each episode at rest under x₀
        rest_grid=(x0 - 1e-3, x0 + 1e-3, 2),
        seed=seed,
        device=device,
        components=components,  # --components K: ch. 7.3's mixture of readouts
        vote=vote,  # --vote P: agents of P voting critics (ch. 4.7)
    )
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(MODIFIED_MOUNTAIN_CAR_EPSILON.scaled(scale), hold=10),  # held: finds the goal
        horizon=150,
        window=15_000,  # weights summing to 15k rows: λ = 1 − 1000 / 15000 per refit
        window_shape="exponential",  # ahead of sliding windows (docs/results.md)
        fit_every=1000,
        ridge=1e-6,
        standardize=True,
        fit_random=True,
        select_readouts=select_readouts,  # --select-readouts: keep a refit only if no worse
        seed=seed,
        writer=writer,
    )
    shaping = {"goal_steps": MODIFIED_MOUNTAIN_CAR_GOAL_STEPS.scaled(scale)}
    steps = 1000 * max(1, round(STEPS * scale / 1000))
    scored = 1000 * max(1, round(SCORED * scale / 1000))
    return trainer, shaping, steps, scored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--scale", type=float, default=0.2, help="fraction of the 155k run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--components", type=int, default=1, help="K: mixture of readouts")
    parser.add_argument("--vote", type=int, default=1, help="P: voting critics per agent")
    parser.add_argument(
        "--select-readouts",
        action="store_true",
        help="keep a refit only if its greedy episode is no longer (rl.trainers.selection)",
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--plots", default=None, help="write the learning curve here")
    parser.add_argument("--logdir", default="runs/modified_mountain_car")
    args = parser.parse_args()

    minimum = modified_mountain_car_optimum(150, goal_steps=10).mean_steps
    print(f"minimum time at T_goal = 10 (value iteration): {minimum:.0f} steps per goal")
    writer = SummaryWriter(f"{args.logdir}/esn-lr_scale{args.scale}")
    trainer, shaping, steps, scored = esn_lr(
        args.trials,
        args.scale,
        args.seed,
        args.device,
        writer,
        args.components,
        args.vote,
        args.select_readouts,
    )
    trainer.add_callback(ProgressPrinter(steps, every=max(1000, steps // 10 // 1000 * 1000)))
    records = trainer.run(steps, (), shaping)  # (steps // 1000, trials) goals per 1000 steps

    ept = records[-scored // 1000 :].double().mean(0)  # per trial, over the scored segment
    ours = dict(
        mean=ept.mean(),
        best_tenth=ept.topk(max(1, round(0.1 * len(ept)))).values.mean(),
        best=ept.max(),
    )
    ours = {k: 1000 / float(v) if v > 0 else float("inf") for k, v in ours.items()}
    print(f"\n{'steps per goal':>22} {'mean':>7} {'best 10%':>8} {'best':>6}")
    for name, row in (("ESN_lr", ours), ("thesis (its simulator)", THESIS)):
        print(f"{name:>22} {row['mean']:>7.1f} {row['best_tenth']:>8.1f} {row['best']:>6.1f}")
    print(
        f"\n{float((ept > 0).double().mean()):.0%} of trials reach the goal while scored; "
        f"the best trial takes {ours['best'] / minimum:.2f}× the minimum time"
    )
    if args.plots:
        save_learning_curve(records, ept, minimum, args.plots, writer)
    writer.close()


def save_learning_curve(records, ept, minimum, directory, writer) -> None:
    from rl.plots import learning_curve, save_figure

    title = f"{PROBLEM}: ESN_lr, {records.shape[1]} trials"
    figure = learning_curve(records, ept, minimum, THESIS, title)
    print(f"figure: {save_figure(figure, directory, f'{PROBLEM}-quick', writer)}")


if __name__ == "__main__":
    main()
