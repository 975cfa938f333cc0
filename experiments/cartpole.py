"""ESN_lr on Gymnasium's CartPole-v1 with the velocities masked (the RL Zoo's
CartPoleNoVel-v1), through ``rl.envs.gym.FromGymnasium``: 1e5 steps per trial.

    python -m experiments.cartpole --trials 30
    python -m experiments.cartpole --list

The problem is :mod:`experiments.problems`' ``"cartpole-novel"`` and the learner the recipe
``esn-lr`` of :mod:`experiments.recipes.cartpole`, built by :func:`experiments.problems.build`
like every harness's.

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

import torch

from .problems import CARTPOLE_SCORED, build
from .recipe import changed, parse_changes
from .recipes import RECIPES, recipe_list

LIMIT = 500  # the length of CartPole-v1's episodes


def build_trainer(
    trials: int,
    seed: int,
    hidden_size: int = 200,
    horizon: int = 100,
    *,
    scaled: bool = True,
    gamma: float = 1.0,
    changes: dict | None = None,
):
    """ESN_lr on ``trials`` CartPole-v1 elements seeded ``seed`` (the recipe ``esn-lr`` with
    these settings). ``scaled`` divides x and θ by their limits, so both reach ±1 at a fall
    and the reservoir's input scale is 1 for each; otherwise they enter raw (θ within
    ±0.21: the pole's angle then barely moves the reservoir). Measured (30 trials, seeds
    0…29): scaled, a median of 500 steps per fall; raw, 175."""
    recipe = RECIPES["cartpole-novel"]["esn-lr"].but(
        critic_kwargs=dict(hidden_size=hidden_size),
        trainer_kwargs=dict(horizon=horizon, gamma=gamma),
    )
    recipe = changed(recipe, changes or {}, "esn-lr")
    return build("cartpole-novel", recipe, trials, seed=seed, env_kwargs=dict(scaled=scaled))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hidden-size", type=int, default=200)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--gamma", type=float, default=1.0)
    parser.add_argument("--raw", action="store_true", help="x and θ unscaled")
    parser.add_argument("--change", action="append", default=[], metavar="NAME=VALUE[,…]")
    parser.add_argument("--list", action="store_true", help="print the recipes")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.list:
        print(recipe_list("cartpole-novel"))
        return
    try:
        changes = parse_changes(args.change)
    except ValueError as error:
        parser.error(str(error))
    run = build_trainer(
        args.trials,
        args.seed,
        args.hidden_size,
        args.horizon,
        scaled=not args.raw,
        gamma=args.gamma,
        changes=changes,
    )
    records, seconds = run.train()  # falls per 1000 steps, (100, trials)
    falls = records[-CARTPOLE_SCORED // 1000 :].sum(0).double()
    length = torch.where(falls > 0, CARTPOLE_SCORED / falls.clamp(min=1), float(LIMIT))
    length = length.clamp(max=LIMIT)
    print(
        f"CartPole-v1 without velocities, ESN_lr N = {args.hidden_size}, h = {args.horizon}, "
        f"γ = {args.gamma}, {'raw' if args.raw else 'scaled'} (x, θ), "
        f"{args.trials} trials × {run.problem.steps} steps in {seconds:.0f} s"
    )
    print(
        f"steps per fall over the last {CARTPOLE_SCORED} steps (capped at {LIMIT}): median "
        f"{length.median():.0f}, mean {length.mean():.0f}, 10th percentile "
        f"{length.quantile(0.1):.0f}; trials at ≥ 475: {int((length >= 475).sum())}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(config=vars(args), length=length.tolist(), seconds=seconds), f)


if __name__ == "__main__":
    main()
