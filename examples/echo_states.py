"""Chapter 5.4: what the echo states of a position-only critic encode (Fig. 5.6).

    python examples/echo_states.py                         # quick: 30 trials, 31k steps
    python examples/echo_states.py --repeats 5 --plots figures

With ``--plots`` it also draws Fig. 5.2: the echo states and Q of a greedy rollout after a
tenth, half and all of training (each look leaves the training run as it was).

ESN_lr learns Mountain Car from the car's position alone (the chapter-5 recipe, as
``examples/mountain_car.py``). Then each trained critic drives the car greedily for 3000
steps while its echo states are recorded beside the true (x, ẋ); K-means (K = 20, one
batched fit for all trials) clusters each trial's echo states, and the fraction of the
variance of x and of ẋ that the clusters explain says what the reservoir holds. The
observation is x only: the yardstick is the same clustering of x itself, and what the echo
states explain of ẋ beyond it is the velocity the reservoir reconstructs.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import torch

from rl.analysis import GreedyRollout, echo_state_map, greedy_rollout
from rl.critics import ESNCritic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.schedules import ESN_EPSILON, StagedSchedule
from rl.trainers import Exploration, FiniteHorizonTrainer


def esn_lr(trials: int, repeats: int, seed: int):
    """ESN_lr on position-only Mountain Car (the chapter-5 recipe): trainer and schedule."""
    schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)
    env = MountainCar(trials, seed=seed, observe="position")
    critic = ESNCritic(
        trials,
        100,
        episode_start="rest",
        rest_grid=(env.start_low, env.start_high, 171),
        seed=seed,
    )
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(schedule.as_piecewise(), hold=5),
        horizon=60,
        window=50_000,
        fit_every=1000,
        ridge=1e-6,
        standardize=True,
        fit_random=True,
        seed=seed,
    )
    return trainer, schedule


def glimpse(trainer, steps: int) -> GreedyRollout:
    """A greedy rollout of every trial that leaves the training run as it was: the trainer's
    whole state is saved before and restored after (a later ``run`` continues exactly)."""
    saved = copy.deepcopy(trainer.state_dict())
    rollout = greedy_rollout(trainer.critic, trainer.env, steps)
    trainer.load_state_dict(saved)
    return rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1, help="n: the 31k·n-step schedule")
    parser.add_argument("--steps", type=int, default=3000, help="greedy steps recorded")
    parser.add_argument("--clusters", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plots", type=Path)
    args = parser.parse_args()

    trainer, schedule = esn_lr(args.trials, args.repeats, args.seed)
    total, phases = schedule.total_steps, []
    for end in (total // 10, total // 2, total):  # Fig. 5.2: a look at three phases
        records = trainer.run(end, schedule.restarts())
        phases.append((f"after {end // 1000}k steps", glimpse(trainer, 300)))
    ept = final_five(records)
    rollout = greedy_rollout(trainer.critic, trainer.env, args.steps)
    found = echo_state_map(rollout, args.clusters, seed=args.seed)
    x, v = found.explained[:, 0], found.explained[:, 1]
    # the yardstick: the same clustering of the observation itself (x alone)
    observed = GreedyRollout(rollout.states[..., :1], rollout.states, rollout.actions)
    baseline = echo_state_map(observed, args.clusters, seed=args.seed).explained[:, 1]
    print(f"ESN_lr, {args.trials} trials × {schedule.total_steps} steps: EPT {ept.mean():.1f}")
    print(
        f"variance explained by {args.clusters} echo-state clusters over {args.steps} greedy "
        f"steps, mean (min–max) over trials:\n"
        f"  position x (observed):     {x.mean():.3f} ({x.min():.3f}–{x.max():.3f})\n"
        f"  velocity ẋ (not observed): {v.mean():.3f} ({v.min():.3f}–{v.max():.3f})\n"
        f"  ẋ from clusters of x alone: {baseline.mean():.3f} "
        f"({baseline.min():.3f}–{baseline.max():.3f})"
    )
    if args.plots:
        from rl.plots import echo_dynamics, echo_state_clusters, save_figure

        best = int(ept.argmax())
        figure = echo_state_clusters(rollout, found, best)
        print(f"figure: {save_figure(figure, args.plots, 'echo-state-clusters')}")
        critic = trainer.critic  # the three units the final readout weights most
        weights = critic.readout.weight[best, 0, critic.state_columns].abs()
        units = weights.topk(3).indices.tolist()
        drawn = [(label, r.echo_states[:, best], r.values[:, best]) for label, r in phases]
        figure = echo_dynamics(drawn, units)
        print(f"figure: {save_figure(figure, args.plots, 'echo-dynamics')} (Fig. 5.2)")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
