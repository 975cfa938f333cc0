"""ESN_lr on Gymnasium's CartPole-v1 with the velocities masked (the RL Zoo's
CartPoleNoVel-v1), through ``rl.envs.gym.FromGymnasium``: 1e5 steps per trial.

    python -m experiments.cartpole --trials 30

Each trial is one element of a Gymnasium vector env; the critic sees (x, θ), each divided
by its limit (2.4, 12°; ``--raw``: unscaled), and the two actions one-hot; the
finite-horizon return is the number of steps survived within the horizon (the
environment's own +1 rewards, ``rewards="native"``). Training runs without
the 500-step time limit (a truncation would look like a fall to a finite-horizon return);
the score caps each trial's steps per fall at 500, the limit of CartPole-v1's episodes,
over the final ε = 0 segment. The RL Zoo's tuned RecurrentPPO reaches 500 in 1e5 steps.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import TransformObservation

from rl.critics import ESNCritic
from rl.envs.gym import FromGymnasium
from rl.schedules import PiecewiseConstant
from rl.trainers import Exploration, FiniteHorizonTrainer

STEPS, SCORED, LIMIT = 100_000, 10_000, 500
EPSILON = PiecewiseConstant.switched_at([0.3, 0.1, 0.03, 0.0], [20_000, 50_000, 90_000])


# the limits of CartPole-v1's episodes: |x| < 2.4, |θ| < 12° (0.2095 rad)
LIMITS = np.array([2.4, 0.0, 0.2095, 0.0])


def build(
    trials: int,
    seed: int,
    hidden_size: int = 200,
    horizon: int = 100,
    *,
    scaled: bool = True,
    gamma: float = 1.0,
):
    """ESN_lr on ``trials`` CartPole-v1 elements seeded ``seed``. ``scaled`` divides x and θ
    by their limits (Gymnasium's ``TransformObservation``), so both reach ±1 at a fall and
    the reservoir's input scale is 1 for each; otherwise they enter raw (θ within ±0.21:
    the pole's angle then barely moves the reservoir). Measured (30 trials, seeds 0…29):
    scaled, a median of 500 steps per fall; raw, 175."""
    vector = gymnasium.make_vec(
        "CartPole-v1",
        num_envs=trials,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
        max_episode_steps=10 * STEPS,  # no truncation while training (docstring)
    )
    if scaled:
        scale = np.where(LIMITS > 0, 1 / np.where(LIMITS > 0, LIMITS, 1), 1.0)
        vector = TransformObservation(vector, lambda obs: obs * scale)
    env = FromGymnasium(vector, observe=[0, 2], rewards="native", seed=seed)  # (x, θ)
    critic = ESNCritic(
        trials,
        hidden_size,
        observation_size=2,
        actions=2,  # push left, push right: unordered, one-hot
        input_scale=1.0,  # θ stays within ±0.21 rad: a larger scale than Mountain Car's
        episode_start="rest",
        seed=seed,
    )
    trainer = FiniteHorizonTrainer(
        env,
        critic,
        Exploration(EPSILON, hold=1),
        horizon=horizon,
        gamma=gamma,
        window=20_000,
        fit_every=1000,
        ridge=1e-6,
        standardize=True,
        fit_random=True,
        seed=seed,
    )
    return trainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hidden-size", type=int, default=200)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--gamma", type=float, default=1.0)
    parser.add_argument("--raw", action="store_true", help="x and θ unscaled (the first recipe)")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    trainer = build(
        args.trials,
        args.seed,
        args.hidden_size,
        args.horizon,
        scaled=not args.raw,
        gamma=args.gamma,
    )
    start = time.perf_counter()
    records = trainer.run(STEPS)  # falls per 1000 steps, (100, trials)
    seconds = time.perf_counter() - start
    falls = records[-SCORED // 1000 :].sum(0).double()
    length = torch.where(falls > 0, SCORED / falls.clamp(min=1), float(LIMIT)).clamp(max=LIMIT)
    print(
        f"CartPole-v1 without velocities, ESN_lr N = {args.hidden_size}, h = {args.horizon}, "
        f"γ = {args.gamma}, {'raw' if args.raw else 'scaled'} (x, θ), "
        f"{args.trials} trials × {STEPS} steps in {seconds:.0f} s"
    )
    print(
        f"steps per fall over the last {SCORED} steps (capped at {LIMIT}): median "
        f"{length.median():.0f}, mean {length.mean():.0f}, 10th percentile "
        f"{length.quantile(0.1):.0f}; trials at ≥ 475: {int((length >= 475).sum())}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), length=length.tolist(), seconds=seconds), f)


if __name__ == "__main__":
    main()
