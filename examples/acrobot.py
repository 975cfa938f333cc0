"""Chapter 6.2: Acrobot swung up from the dead hang, seen through its two angles only.

    python examples/acrobot.py                          # quick: 10 trials, 1/5 schedule
    python examples/acrobot.py --scale 1 --trials 150   # the thesis's run
    python examples/acrobot.py --integrator semi-implicit   # Sutton's Euler substeps

A chaotic four-dimensional system observed through (θ₁, θ₂): the velocities must be read
from the history. ESN_lr (thesis Algorithm 3) reads (θ₁, θ₂, a, b) into 400 leaky units
(Δt = 0.2) and fits its readout on finite-horizon returns (h = 200) every 1000 steps over an
exponential window: the older rows weigh λ = 0.933 less at every refit, 15k rows in all (the
thesis slides a 20k-step window). The goal height is shaped 0.5 → 1.0 while ε falls
0.8 → 0 (ch. 6.2.4); the final ε = 0 segment at height 1 is scored in steps per goal and
against the minimum time of the same dynamics (a beam search over torque sequences,
``rl.optimal``).

The integrator matters more than anything a learner does: explicit Euler substeps pump
energy into the pendulum and it swings itself up, and semi-implicit Euler gains energy over
long free swings, so the default is RK4 (as Gymnasium's), whose error only removes energy
(:class:`rl.envs.Acrobot`).
Beyond the thesis (as in chapter 5): random actions held U{1..5} steps, the echo state
started at rest, random-action rows kept, ridge 1e-6 on standardised features, and a
spectral radius of 0.5 and an input scale of 0.07 (the thesis: 0.9 and 0.14; chosen by
``experiments.reservoir_screen`` on tuning seeds), and the exponential window (screened on
tuning seeds with ``experiments.chapter6 --change window_shape=… --change window=…``: ahead
of a sliding 40k window, itself ahead of the thesis's 20k), which keeps one float64 total per
trial instead of the window's blocks (5.3 MB instead of 53 MB packed).
``python -m experiments.chapter6 acrobot`` runs the thesis's literal recipe and baselines.

``--components K`` makes the readout a mixture of K readouts gated on the echo state (ch.
7.3, :class:`rl.critics.MixtureCritic`); ``--vote P`` makes each trial an agent of P
critics that vote (ch. 4.7, :class:`rl.critics.VotingCritic`).
"""

from __future__ import annotations

import argparse

from torch.utils.tensorboard import SummaryWriter

from rl.critics import esn_critic
from rl.envs import Acrobot
from rl.optimal import acrobot_minimum_time
from rl.schedules import ACROBOT_EPSILON, ACROBOT_HEIGHT
from rl.trainers import Exploration, FiniteHorizonTrainer, ProgressPrinter

PROBLEM = "acrobot"
THESIS = dict(mean=188.7, best_tenth=152.2, best=109.0)  # steps per goal, its simulator
STEPS, SCORED = 170_000, 20_000  # the run, and its final ε = 0, height-1 segment


def esn_lr(
    trials: int,
    scale: float,
    seed: int,
    device: str,
    integrator: str,
    writer=None,
    components=1,
    vote=1,
    select_readouts=False,
):
    """ESN_lr on the angles-only Acrobot: trainer, shaping, steps, scored."""
    env = Acrobot(
        trials,
        seed=seed,
        observe="angles",  # (θ₁, θ₂), unwrapped
        angle_convention="thesis",
        integrator=integrator,
        device=device,
    )  # episodes capped at 5000 steps
    critic = esn_critic(  # an ESN critic per trial, a mixture of readouts, or voters
        trials,
        400,  # N; input (θ₁, θ₂, a, b = 0.2); features [u, x, u², x²]: 808
        observation_size=2,
        spectral_radius=0.5,  # the thesis's 0.9 and 0.14 learn worse here
        input_scale=0.07,  # (docs/results.md, the chapter-6 recipes)
        time_constant=0.44,  # leaky integrator, ch. 5.1.3: C = 0.44, a = 0.9, Δt = 0.2
        decay=0.9,
        dt=0.2,
        episode_start="rest",
        seed=seed,
        device=device,
        components=components,  # --components K: ch. 7.3's mixture of readouts
        vote=vote,  # --vote P: agents of P voting critics (ch. 4.7)
    )
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(ACROBOT_EPSILON.scaled(scale), hold=5),
        horizon=200,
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
    shaping = {"height": ACROBOT_HEIGHT.scaled(scale)}
    steps = 1000 * max(1, round(STEPS * scale / 1000))
    scored = 1000 * max(1, round(SCORED * scale / 1000))
    return trainer, shaping, steps, scored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--scale", type=float, default=0.2, help="fraction of the 170k run")
    parser.add_argument("--integrator", default="rk4", choices=["rk4", "semi-implicit"])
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
    parser.add_argument("--logdir", default="runs/acrobot")
    args = parser.parse_args()

    search = acrobot_minimum_time(1.0, beam=10_000, resolution=0.1, integrator=args.integrator)
    minimum = search.steps
    print(f"minimum time to height 1 (beam search): {minimum} steps ({args.integrator})")
    writer = SummaryWriter(f"{args.logdir}/esn-lr_{args.integrator}_scale{args.scale}")
    trainer, shaping, steps, scored = esn_lr(
        args.trials,
        args.scale,
        args.seed,
        args.device,
        args.integrator,
        writer,
        args.components,
        args.vote,
        args.select_readouts,
    )
    trainer.add_callback(ProgressPrinter(steps, every=max(1000, steps // 10 // 1000 * 1000)))
    trainer.run(steps - scored, (), shaping)
    trainer.shortest_goal_episode.zero_()  # the best episode of the scored segment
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
    shortest = trainer.shortest_goal_episode
    best_episode = int(shortest[shortest > 0].min()) if bool((shortest > 0).any()) else None
    print(
        f"\nas multiples of the minimum time: mean {ours['mean'] / minimum:.2f}, best 10 % "
        f"{ours['best_tenth'] / minimum:.2f}, best {ours['best'] / minimum:.2f}; shortest "
        f"episode {best_episode} steps (thesis: 87)"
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
