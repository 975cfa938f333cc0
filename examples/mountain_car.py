"""Chapter 5: Mountain Car seen through its position only, learned by an echo state network.

    python examples/mountain_car.py                # 30 trials, the 31k-step schedule (~30 s)
    python examples/mountain_car.py --repeats 5    # the 155k-step schedule
    python examples/mountain_car.py --repeats 5 --checkpoint runs/ckpt   # stop and resume

ESN_lr (thesis Algorithm 3): one reservoir per trial reads the car's position x, the
candidate action and a bias; Q of each action is the readout of the echo state that action
would produce. Every 1000 steps the readout is refitted by least squares on finite-horizon
returns over a window of the last 50k steps. Beside it, the thesis's reference: a lookup
table over the full state (x, ẋ), trained by SARSA. Both are scored as the thesis does —
goals per 1000 steps (EPT), the mean of each trial's final five records — and as fractions
of the value-iteration optimum of the same dynamics. All trials run as one batched program.

Beyond the thesis (each change is measured by ``python -m experiments.mountain_car_ablation``):
random actions are held for U{1..5} steps, episodes start the echo state at rest under x₀,
random-action rows stay in the fit, the horizon is 60 and the ridge 1e-6 on standardised
features. ``python -m experiments.mountain_car --full`` runs every critic of Tables 5.1/5.2.

``--components K`` makes ESN_lr's readout a mixture of K readouts gated on the echo state
(ch. 7.3, :class:`rl.critics.MixtureCritic`); ``--vote P`` makes each trial an agent of P
critics that vote (ch. 4.7, :class:`rl.critics.VotingCritic`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torch.utils.tensorboard import SummaryWriter

from rl.critics import TableCritic, esn_critic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.optimal import mountain_car_optimum
from rl.schedules import ESN_EPSILON, PiecewiseConstant, StagedSchedule
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer

THESIS = {"table": (49.9, 3.1, 56.5), "esn-lr": (29.0, 12.3, 42.6)}  # @155k: mean, std, max


def esn_lr(trials: int, repeats: int, seed: int, device: str, writer=None, components=1, vote=1):
    """ESN_lr on position-only Mountain Car: the trainer and its schedule."""
    schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)  # ε per stage of 1000, 5000×6
    env = MountainCar(trials, seed=seed, observe="position", device=device)
    critic = esn_critic(  # an ESN critic per trial, a mixture of readouts, or voters
        trials,
        100,  # N reservoir units; input (x, a, b = 0.2); features [u, x, u², x²]: 206
        episode_start="rest",  # the echo state starts each episode at rest under x₀
        rest_grid=(env.start_low, env.start_high, 171),  # rest states tabulated over x₀
        seed=seed,
        device=device,
        components=components,  # --components K: ch. 7.3's mixture of readouts
        vote=vote,  # --vote P: agents of P voting critics (ch. 4.7)
    )
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(schedule.as_piecewise(), hold=5),  # random actions held U{1..5} steps
        horizon=60,  # Q̂(t) = sum of the next 60 rewards (or up to the goal)
        window=50_000,
        fit_every=1000,
        ridge=1e-6,
        standardize=True,  # the ridge on standardised features
        fit_random=True,  # random-action rows stay in the fit
        seed=seed,
        writer=writer,
    )
    return trainer, schedule


def lookup_table(trials: int, repeats: int, seed: int, device: str, writer=None):
    """The full-state lookup table with SARSA (α = 0.5, γ = 1), greedy on Q₀ = 0."""
    schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)  # only its length is used
    env = MountainCar(trials, seed=seed, observe="full", device=device)
    greedy = Exploration(PiecewiseConstant((0.0,), ()))  # the optimistic Q₀ explores
    trainer = SarsaTrainer(
        env, TableCritic(trials).to(device), greedy, rate=0.5, gamma=1.0, seed=seed, writer=writer
    )
    return trainer, schedule


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1, help="n: the 31k·n-step schedule")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--components", type=int, default=1, help="K: mixture of readouts")
    parser.add_argument("--vote", type=int, default=1, help="P: voting critics per agent")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--logdir", default="runs/mountain_car")
    parser.add_argument("--json", default=None)
    parser.add_argument("--plots", default=None, help="write the learning curves here")
    parser.add_argument("--checkpoint", default=None, help="folder: save there, resume from it")
    parser.add_argument("--checkpoint-every", type=int, default=10_000)
    args = parser.parse_args()

    optimum = mountain_car_optimum(300)  # value iteration on a 300 × 300 grid
    opt = optimum.escapes_per_1000_steps
    print(f"value-iteration optimum: {optimum.mean_steps:.2f} steps to goal, EPT {opt:.1f}\n")
    print(
        f"{'critic':>8} {'trials':>6} {'steps':>7} {'mean EPT':>15} {'max':>6} {'mean/opt':>8} "
        f"{'max/opt':>7}   thesis @155k mean (max)"
    )
    results = []
    for name, make in (("table", lookup_table), ("esn-lr", esn_lr)):
        writer = SummaryWriter(f"{args.logdir}/{name}_n{args.repeats}")
        if name == "esn-lr":
            trainer, schedule = esn_lr(
                args.trials,
                args.repeats,
                args.seed,
                args.device,
                writer,
                args.components,
                args.vote,
            )
        else:
            trainer, schedule = make(args.trials, args.repeats, args.seed, args.device, writer)
        save = {}
        if args.checkpoint:  # every few steps; a rerun with the same flags resumes from it
            path = Path(args.checkpoint) / f"{name}_n{args.repeats}_seed{args.seed}.pt"
            if path.exists():
                trainer.load_checkpoint(path)
                print(f"{name}: resuming {path} at step {trainer.step_count}")
            save = dict(checkpoint=path, checkpoint_every=args.checkpoint_every)
        records = trainer.run(schedule.total_steps, schedule.restarts(), **save)  # (R, trials)
        ept = final_five(records)
        mean, std, best = float(ept.mean()), float(ept.std()), float(ept.max())
        thesis = THESIS[name]
        print(
            f"{name:>8} {args.trials:>6} {schedule.total_steps:>7} {mean:>8.1f} ± {std:<4.1f} "
            f"{best:>6.1f} {mean / opt:>8.2f} {best / opt:>7.2f}   "
            f"{thesis[0]} ± {thesis[1]} ({thesis[2]})"
        )
        results.append(dict(critic=name, final_five_ept=ept.tolist(), mean=mean, std=std))
        if args.plots:
            from rl.plots import learning_curve, save_figure

            title = f"Mountain Car: {name}, {args.trials} trials"
            figure = learning_curve(records, ept, optimum.mean_steps, None, title)
            save_figure(figure, args.plots, f"mountain-car-{name}", writer)
        writer.close()
    print(
        f"\nThe thesis's table reaches {THESIS['table'][0]} EPT, above this simulator's optimum "
        "of its own dynamics: compare fractions of the optimum."
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), optimum=vars(optimum), results=results), f, indent=2)


if __name__ == "__main__":
    main()
