"""Chapter 4.4–4.5 and 5.2: the attractor a learner builds. Closed-loop fixed points of the
greedy policy at rest (ẋ = 0), their stability classes (eq. 4.4) and their mobility while
a lookup table and a 50-unit network learn the full-state Mountain Car, and ESN_lr the
position-only one (``--recipe esn-lr``: the probe of ch. 5.2.1 stands in for a velocity
perturbation).

    python examples/attractor.py                       # quick: 30 trials, 31k steps
    python examples/attractor.py --trials 150 --repeats 5 --plots figures
    python examples/attractor.py --recipe esn-lr

Every 1000 steps the analysis reads each trial's critic (without changing it): where the
car could rest under the greedy policy, and whether it is pulled back (stable), pushed away
(unstable) or half of each (semi-stable). A mobility event is a grid cell whose fixed point
appears, disappears or changes class between records. The yardstick is the optimal
policy's own attractor (value iteration on the same dynamics); the thesis's table shows
fixed points at x ≈ −0.545, 0.388 and 0.418 (Fig. 4.5), the last two a saddle.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from rl.analysis import (
    FixedPoints,
    fixed_points,
    greedy_policy,
    greedy_rollout,
    phase_portrait,
    record_fixed_points,
    rest_acceleration,
)
from rl.critics import ESNCritic, FNNCritic, TableCritic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.optimal import value_iteration
from rl.schedules import (
    ESN_EPSILON,
    MOUNTAIN_CAR_GOALS,
    NN_EPSILON,
    PiecewiseConstant,
    StagedSchedule,
)
from rl.trainers import Exploration, FiniteHorizonTrainer, SarsaTrainer


def learner(name: str, trials: int, repeats: int, seed: int):
    """The chapter-5 full-state learners: trainer, schedule and goal shaping."""
    schedule = StagedSchedule(NN_EPSILON, repeats=repeats)
    env = MountainCar(trials, seed=seed, observe="full")
    if name == "table":  # SARSA, α 0.5, γ 1, greedy on its optimistic Q₀ = 0
        greedy = Exploration(PiecewiseConstant((0.0,), ()))
        trainer = SarsaTrainer(env, TableCritic(trials), greedy, rate=0.5, gamma=1.0, seed=seed)
        return trainer, schedule, {}
    if name == "esn-lr":  # position only: analysed by the probe of ch. 5.2.1
        schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)
        env = MountainCar(trials, seed=seed, observe="position")
        rest = (env.start_low, env.start_high, 171)
        critic = ESNCritic(trials, 100, episode_start="rest", rest_grid=rest, seed=seed)
        trainer = FiniteHorizonTrainer(
            env,
            critic,
            Exploration(schedule.as_piecewise(), hold=5),
            horizon=60,
            window=50_000,
            ridge=1e-6,
            standardize=True,
            fit_random=True,
            seed=seed,
        )
        return trainer, schedule, {}
    # NN₅₀: SARSA rate 1, γ 0.95, ε of the thesis's NN schedule, held random actions, and
    # the goal shaped 0 → 0.25 → 0.5
    critic = FNNCritic(trials, 50, observation_size=2, seed=seed)
    exploration = Exploration(schedule.as_piecewise(), hold=5)
    trainer = SarsaTrainer(
        env, critic, exploration, rate=1.0, gamma=0.95, skip_random=False, seed=seed
    )
    return trainer, schedule, {"x_goal": StagedSchedule(MOUNTAIN_CAR_GOALS, repeats=repeats)}


def optimal_attractor() -> FixedPoints:
    """Fixed points of the minimum-time policy (value iteration, 300² grid)."""
    env = MountainCar(1)
    vf = value_iteration(env, 300, 300)

    def policy(states):  # (1, G, 2) → (1, G)
        return vf.policy(states.reshape(-1, 2)).reshape(states.shape[:-1])

    return fixed_points(env, policy)


def draw_attractor(name, trainer, records, final, best, optimum, directory) -> None:
    """The best trial's bifurcation diagram (Fig. 4.6, 4.8, 5.3) and its final attractor:
    for the full-state learners ẍ at rest with the fixed points (Fig. 4.5) and the
    closed-loop paths from eight rest states (Fig. 4.7, 4.9); for ESN_lr, which has no
    policy at arbitrary states, the path its greedy policy takes (Fig. 5.4)."""
    from rl.plots import (
        bifurcation_diagram,
        fixed_point_analysis,
        phase_portrait_figure,
        save_figure,
        state_trajectories,
    )

    figures = {f"bifurcation-{name}": bifurcation_diagram(records, best, reference=optimum)}
    if name == "esn-lr":
        steps = 600
        rollout = greedy_rollout(trainer.critic, trainer.env, steps)
        lengths = torch.full((trainer.env.num_envs,), steps)
        figures[f"attractor-{name}"] = state_trajectories(rollout.states, lengths, [best])
    else:
        policy = greedy_policy(trainer.critic)
        at_rest = rest_acceleration(trainer.env, policy, final.grid)
        figures[f"fixed-points-{name}"] = fixed_point_analysis(final.grid, at_rest, final, best)
        starts = torch.stack([torch.linspace(-1.1, 0.3, 8), torch.zeros(8)], -1)
        paths = phase_portrait(trainer.env, policy, starts)
        figures[f"attractor-{name}"] = phase_portrait_figure(paths, best, final)
    for file, figure in figures.items():
        print(f"  figure: {save_figure(figure, directory, file)}")


def describe(points: list[tuple[float, str]]) -> str:
    return ", ".join(f"{x:+.3f} {kind}" for x, kind in points) or "none"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--recipe", nargs="+", default=["table", "nn50"], choices=["table", "nn50", "esn-lr"]
    )
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1, help="31k-step schedule repeats")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--plots", type=Path, help="write the bifurcation diagrams and mobility curves here"
    )
    args = parser.parse_args()

    optimum = optimal_attractor().points(0)
    print(f"optimal policy's fixed points: {describe(optimum)}")
    print("thesis (its table, Fig. 4.5): −0.545, +0.388, +0.418\n")
    mobility = {}
    for name in args.recipe:
        trainer, schedule, shaping = learner(name, args.trials, args.repeats, args.seed)
        records = record_fixed_points(
            trainer,
            schedule.total_steps,
            every=1000,
            restarts=schedule.restarts(),
            shaping=shaping,
        )
        ept = final_five(records.goals)
        events = records.mobility().double()  # (R − 1, B)
        mobility[name] = (records.steps, events)
        fifth = max(1, len(events) // 5)
        best = int(ept.argmax())
        final = FixedPoints(records.grid, records.location[-1], records.kind[-1])
        counts = final.count().double()
        print(
            f"{name}: final EPT {ept.mean():.1f} ± {ept.std():.1f}; mobility events per "
            f"record {events[:fifth].mean():.2f} in the first fifth, "
            f"{events[-fifth:].mean():.2f} in the last; fixed points at the end "
            f"{counts.mean():.1f} per trial (range {counts.min():.0f}–{counts.max():.0f})"
        )
        print(f"  best trial ({best}, EPT {ept[best]:.1f}): {describe(final.points(best))}")
        if args.plots:
            draw_attractor(name, trainer, records, final, best, optimum, args.plots)
    if args.plots:
        from rl.plots import mobility_curves, save_figure

        fig = mobility_curves(mobility, smooth=3)
        print(f"figure: {save_figure(fig, args.plots, 'mobility')} (Fig. 5.7)")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
