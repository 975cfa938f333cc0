"""Where a learned Mountain Car policy loses its goals: train a recipe, freeze its readouts,
and compare every greedy action with the value-iteration policy at the true state.

    python -m experiments.mountain_car_audit --critic esn-lr esn-lstd-mor-delay --trials 30

A learner's score (the final-five EPT of ``experiments.mountain_car``) is taken under the
final exploration (ε = 0.01, held random actions), whose ceiling is 0.95 of the optimum
(``experiments.mountain_car_policies``). Here the trained critic acts greedily with no
exploration and no more fits, from fresh uniform starts: its EPT at ε = 0, the fraction of
its actions the optimal policy shares, and the same for the first push from rest (the
decision a position-only learner has to get right at every start: optimally −1 for
x₀ ∈ [−0.45, 0.30] and +1 outside), per 0.1-wide bin of the start position.
"""

from __future__ import annotations

import argparse

import torch

from rl.analysis import greedy_steps
from rl.envs import MountainCar
from rl.optimal import value_iteration

from .problems import build
from .recipes import RECIPES as ALL_RECIPES

RECIPES = ALL_RECIPES["mountain-car"]

BIN_WIDTH = 0.1


@torch.no_grad()
def audit(critic, env: MountainCar, optimal, steps: int) -> dict:
    """Roll ``critic`` (``q_values``/``commit``/``reset``) out greedily on ``env`` for
    ``steps`` steps from a fresh reset, comparing its actions with ``optimal`` (full state
    (B, 2) → action indices (B,)). Returns EPT (goals per 1000 steps, mean over trials),
    the agreement over all steps, over first actions of episodes, and the first actions'
    agreement per start-position bin (list, NaN where no episode started)."""
    B = env.num_envs
    obs = env.reset()
    critic.reset(None, obs)
    bins = round((env.start_high - env.start_low) / BIN_WIDTH)
    first_hits = torch.zeros(bins, dtype=torch.float64)
    first_counts = torch.zeros(bins, dtype=torch.float64)
    x0 = env.full_state[:, 0].clone()
    first = torch.ones(B, dtype=torch.bool)  # the next action starts an episode
    agree = goals = 0.0
    for action, _, state, _, terminated, done in greedy_steps(critic, env, obs, steps):
        same = (action == optimal(state)).double()
        agree += float(same.sum())
        where = ((x0 - env.start_low) / BIN_WIDTH).long().clamp(0, bins - 1)
        first_hits.index_add_(0, where, same * first)
        first_counts.index_add_(0, where, first.double())
        goals += float(terminated.sum())
        first = done
        x0 = torch.where(done, env.full_state[:, 0], x0)  # finished trials: their new start
    return dict(
        ept=1000 * goals / (B * steps),
        agreement=agree / (B * steps),
        first_push=float(first_hits.sum() / first_counts.sum()),
        first_push_by_start=(first_hits / first_counts).tolist(),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--critic", choices=list(RECIPES), nargs="+", default=["esn-lr"])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5, help="n: a 31k·n training schedule")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=5000, help="greedy steps audited")
    parser.add_argument("--grid", type=int, default=300)
    args = parser.parse_args()
    optimum = value_iteration(MountainCar(1), args.grid, args.grid)
    starts = MountainCar(1)
    print(
        f"first-push agreement per start bin of {BIN_WIDTH}, "
        f"x₀ = {starts.start_low:+.1f} … {starts.start_high:+.1f}"
    )
    print(f"{'critic':>20} {'trained EPT':>11} {'greedy EPT':>10} {'agree':>6} {'first':>6}  bins")
    for name in args.critic:
        run = build(
            "mountain-car", RECIPES[name], args.trials, repeats=args.repeats, seed=args.seed
        )
        records, _ = run.train()
        trained = run.problem.score(records)
        env = MountainCar(args.trials, seed=args.seed + 777, observe=RECIPES[name].observe)
        r = audit(run.trainer.critic, env, optimum.policy, args.steps)
        bins = " ".join(f"{b:.2f}" for b in r["first_push_by_start"])
        print(
            f"{name:>20} {float(trained.mean()):>11.2f} {r['ept']:>10.2f} "
            f"{r['agreement']:>6.3f} {r['first_push']:>6.3f}  {bins}",
            flush=True,
        )


if __name__ == "__main__":
    main()
