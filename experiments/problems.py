"""The problems every harness runs, and the one way a recipe becomes a trainer on one.

A :class:`Problem` fixes the environment, the ε schedule, the goal shaping, the run's
length, its restarts and how its goal records are scored; a
:class:`~experiments.recipe.Recipe` fixes the learner. :func:`build` makes a trainer of
both (:class:`Run`), for the chapter-5 harness (``"mountain-car"``), the chapter-6 harness
(``"modified-mountain-car"``, ``"acrobot"``), the CartPole harness (``"cartpole-novel"``)
and the screens alike.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from rl.critics import (
    ESNCritic,
    FNNCritic,
    MixtureCritic,
    TableCritic,
    TileCoder,
    TileCodingCritic,
    VotingCritic,
)
from rl.envs import Acrobot, ModifiedMountainCar, MountainCar
from rl.metrics import final_five
from rl.schedules import (
    ACROBOT_EPSILON,
    ACROBOT_HEIGHT,
    ESN_EPSILON,
    MODIFIED_MOUNTAIN_CAR_EPSILON,
    MODIFIED_MOUNTAIN_CAR_GOAL_STEPS,
    MOUNTAIN_CAR_GOALS,
    PiecewiseConstant,
    StagedSchedule,
)
from rl.trainers import Exploration, FiniteHorizonTrainer, LSTDTrainer, SarsaTrainer

from .recipe import RESERVOIR_CRITICS, Recipe

TRAINERS = {"sarsa": SarsaTrainer, "finite-horizon": FiniteHorizonTrainer, "lstd": LSTDTrainer}


@dataclass(frozen=True)
class Problem:
    """One experiment's environment and schedule.

    Attributes:
        name: the harnesses' name for it.
        make: ``make(trials, seed, observe, device, **env_kwargs) -> env``.
        epsilon: the ε schedule of recipes that have none of their own.
        shaping: ``{attribute: schedule}`` of goal shaping; ``shaped``: whether a recipe
            that does not say (``goal_shaping=None``) is shaped.
        steps: the run's length; restarts: the steps at which every trial's episode is
            re-initialised (the stages of Mountain Car's schedule).
        scored: the steps at the run's end that :meth:`score` averages (None: the mean of
            each stage's final five records, chapter 5's EPT).
        observation_size: the positions' or angles' count (what ``observe="position"``
            shows an echo-state critic).
        rest_grid: ``rest_grid(env) -> (low, high, points)``, the start positions over
            which a recipe with ``rest_grid=True`` tabulates its rest states (None: the
            problem has no one-dimensional start to tabulate).
        stages: Mountain Car's staged schedule (its ε, goals and restarts), else None.
    """

    name: str
    make: Callable
    epsilon: PiecewiseConstant
    shaping: dict
    steps: int
    observation_size: int
    scored: int | None = None
    restarts: tuple[int, ...] = ()
    shaped: bool = True
    rest_grid: Callable | None = None
    stages: StagedSchedule | None = None
    env_kwargs: dict = field(default_factory=dict)

    def scaled(self, factor: float) -> Problem:
        """Every switch point, the run and the scored segment ``factor`` times as long
        (whole thousands of steps for the last two): a quick run through the same stages."""
        if self.stages is not None:
            raise ValueError(f"{self.name} runs whole stages: give repeats, not a scale")
        return dataclasses.replace(
            self,
            epsilon=self.epsilon.scaled(factor),
            shaping={k: v.scaled(factor) for k, v in self.shaping.items()},
            steps=1000 * max(1, round(self.steps * factor / 1000)),
            scored=1000 * max(1, round(self.scored * factor / 1000)),
        )

    def epsilon_of(self, values: tuple[float, ...] | None) -> PiecewiseConstant:
        """The ε schedule of a recipe's ``epsilon``: the problem's (None), one value for the
        whole run, or one per stage of a staged problem."""
        if values is None:
            return self.epsilon
        if len(values) == 1:
            return PiecewiseConstant(tuple(values), ())
        if self.stages is None:
            raise ValueError(f"{self.name}: a recipe's own ε is one value, got {values}")
        return dataclasses.replace(self.stages, values=tuple(values)).as_piecewise()

    def score(self, records: torch.Tensor) -> torch.Tensor:
        """Per trial (B,) goals per 1000 steps: the mean over the last ``scored`` steps of
        the goal records (steps // 1000, B), or the final-five EPT of a staged problem."""
        if self.scored is None:
            return final_five(records)
        return records[-(self.scored // 1000) :].double().mean(0)


def mountain_car(repeats: int = 1) -> Problem:
    """Chapter 5's Mountain Car (thesis dynamics): the 31k-step staged schedule repeated
    ``repeats`` times (restarting every trial's episode at each stage), ε by stage, the
    goal shaped x ≥ 0 → 0.25 → 0.5 for recipes that ask (``goal_shaping=True``)."""
    stages = StagedSchedule(ESN_EPSILON, repeats=repeats)
    return Problem(
        name="mountain-car",
        make=lambda trials, seed, observe, device, **kw: MountainCar(
            trials, seed=seed, observe=observe, device=device, **kw
        ),
        epsilon=stages.as_piecewise(),
        shaping={"x_goal": StagedSchedule(MOUNTAIN_CAR_GOALS, repeats=repeats)},
        shaped=False,
        steps=stages.total_steps,
        restarts=tuple(stages.restarts()),
        observation_size=1,
        rest_grid=lambda env: (env.start_low, env.start_high, 171),
        stages=stages,
    )


def _around_start(env) -> tuple[float, float, int]:
    """One start state: a two-point table around it."""
    x0 = float(env.observation[0, 0])
    return (x0 - 1e-3, x0 + 1e-3, 2)


def _acrobot(trials, seed, observe, device, **kwargs):
    observe = "full" if observe == "full" else "angles"
    return Acrobot(
        trials, seed=seed, observe=observe, angle_convention="thesis", device=device, **kwargs
    )


CHAPTER6 = {
    # ch. 6.1.3: start (1.572, 0); T_goal 3 → 10; ε 0.8 → 0 by 110k. T_goal reaches 10 at
    # 140k, so the run goes on to 155k and its last 15k steps (ε = 0, T_goal = 10) are scored.
    "modified-mountain-car": Problem(
        name="modified-mountain-car",
        make=lambda trials, seed, observe, device, **kw: ModifiedMountainCar(
            trials, seed=seed, observe=observe, device=device, **kw
        ),
        epsilon=MODIFIED_MOUNTAIN_CAR_EPSILON,
        shaping={"goal_steps": MODIFIED_MOUNTAIN_CAR_GOAL_STEPS},
        steps=155_000,
        scored=15_000,
        observation_size=1,
        rest_grid=lambda env: _around_start(env),
    ),
    # ch. 6.2.3–6.2.4: dead hang; goal height 0.5 → 1.0 by 95k; ε 0.8 → 0 at 150k; episodes
    # capped at 5000 steps; the last 20k steps (ε = 0, height 1) are scored.
    "acrobot": Problem(
        name="acrobot",
        make=_acrobot,
        epsilon=ACROBOT_EPSILON,
        shaping={"height": ACROBOT_HEIGHT},
        steps=170_000,
        scored=20_000,
        observation_size=2,
    ),
}


# CartPole-v1 with its velocities masked (the RL Zoo's CartPoleNoVel-v1): the limits of its
# episodes, |x| < 2.4 and |θ| < 12° (0.2095 rad), by which (x, θ) are scaled
CARTPOLE_LIMITS = (2.4, 0.0, 0.2095, 0.0)
CARTPOLE_STEPS, CARTPOLE_SCORED = 100_000, 10_000


def _cartpole(trials, seed, observe, device, *, scaled: bool = True):
    """``trials`` CartPole-v1 elements of one Gymnasium vector env (the ``gym`` extra),
    through :class:`rl.envs.gym.FromGymnasium`: (x, θ) (``observe="position"``; divided by
    their limits unless ``scaled=False``) or the full state; the environment's own +1
    rewards; no truncation while training (a time-out would read as a fall)."""
    import gymnasium
    import numpy as np
    from gymnasium.vector import AutoresetMode
    from gymnasium.wrappers.vector import TransformObservation

    from rl.envs.gym import FromGymnasium

    vector = gymnasium.make_vec(
        "CartPole-v1",
        num_envs=trials,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
        max_episode_steps=10 * CARTPOLE_STEPS,
    )
    if scaled:
        limits = np.array(CARTPOLE_LIMITS)
        scale = np.where(limits > 0, 1 / np.where(limits > 0, limits, 1), 1.0)
        vector = TransformObservation(vector, lambda obs: obs * scale)
    observe = [0, 2] if observe == "position" else None  # (x, θ), or all four
    return FromGymnasium(vector, observe=observe, rewards="native", seed=seed)


CARTPOLE = Problem(
    name="cartpole-novel",
    make=_cartpole,
    epsilon=PiecewiseConstant.switched_at([0.3, 0.1, 0.03, 0.0], [20_000, 50_000, 90_000]),
    shaping={},
    shaped=False,
    steps=CARTPOLE_STEPS,
    scored=CARTPOLE_SCORED,
    observation_size=2,
)


def problem(name: str, *, scale: float = 1.0, repeats: int = 1) -> Problem:
    """Problem ``name`` at its length: chapter 6's ``scale`` times as long, Mountain Car's
    schedule ``repeats`` times."""
    if name == "mountain-car":
        if scale != 1.0:
            raise ValueError("mountain-car runs whole stages: give repeats, not a scale")
        return mountain_car(repeats)
    problems = {**CHAPTER6, CARTPOLE.name: CARTPOLE}
    if name not in problems:
        raise ValueError(f"problem must be one of {['mountain-car', *problems]}, got {name!r}")
    if repeats != 1:
        raise ValueError(f"{name} has no stages to repeat: give a scale")
    return problems[name] if scale == 1.0 else problems[name].scaled(scale)


@dataclass
class Run:
    """A built learner: its trainer, its problem and the goal shaping it trains under."""

    trainer: object
    problem: Problem
    shaping: dict
    records: torch.Tensor | None = None  # (steps // 1000, B) goal records, once trained

    def train(self, checkpoint=None, checkpoint_every=None) -> tuple[torch.Tensor, float]:
        """Train the whole schedule: (goal records (steps // 1000, B), wall seconds)."""
        start = time.perf_counter()
        kwargs = (
            {}
            if checkpoint is None
            else dict(checkpoint=checkpoint, checkpoint_every=checkpoint_every)
        )
        problem = self.problem
        self.records = self.trainer.run(problem.steps, problem.restarts, self.shaping, **kwargs)
        return self.records, time.perf_counter() - start


def build(
    problem_name: str,
    recipe: Recipe,
    trials: int,
    *,
    seed: int = 0,
    writer=None,
    env_kwargs: dict | None = None,
    scale: float = 1.0,
    repeats: int = 1,
    reservoir_seed: int | list[int] | None = None,
    stream_seed: list[int] | None = None,
    device: str = "cpu",
) -> Run:
    """The trainer of ``recipe`` on problem ``problem_name`` (:func:`problem`, at ``scale``
    or ``repeats``) for ``trials`` trials. Trial b is seeded ``seed + b``: its environment,
    its critic's draws and its trainer's streams. Echo-state critics' reservoirs are seeded
    by ``reservoir_seed`` where it is given (an int, or one seed per trial; a voting agent's
    seed gives its members' seeds). ``stream_seed`` (one per trial) seeds the trainer's
    streams (exploration and tie-breaks) instead of ``seed``: trial b's are then those of a
    trial seeded ``stream_seed[b]``."""
    task = problem(problem_name, scale=scale, repeats=repeats)
    env = task.make(trials, seed, recipe.observe, device, **(env_kwargs or {}))
    critic = _critic(recipe, task, env, trials, seed, reservoir_seed)
    if recipe.critic not in RESERVOIR_CRITICS:
        critic = critic.to(device)
    trainer = TRAINERS[recipe.trainer](
        env,
        critic,
        Exploration(task.epsilon_of(recipe.epsilon), hold=recipe.hold),
        seed=seed if stream_seed is None else stream_seed,
        writer=writer,
        **recipe.trainer_kwargs,
    )
    shaped = task.shaped if recipe.goal_shaping is None else recipe.goal_shaping
    return Run(trainer, task, dict(task.shaping) if shaped else {})


def _critic(recipe: Recipe, task: Problem, env, trials: int, seed: int, reservoir_seed):
    kwargs = dict(recipe.critic_kwargs)
    if recipe.critic in RESERVOIR_CRITICS:
        reservoirs = seed if reservoir_seed is None else reservoir_seed
        kwargs.setdefault("observation_size", task.observation_size)
        kwargs.setdefault("device", env.device)
        if recipe.rest_grid:
            if task.rest_grid is None:
                raise ValueError(f"{task.name} has no start positions to tabulate rest states")
            kwargs["rest_grid"] = task.rest_grid(env)
        if recipe.critic == "esn-vote":  # P members per agent, member p of agent b: (s + b)·P + p
            population = kwargs.pop("population")
            return VotingCritic.of_esn_critics(trials, population, seed=reservoirs, **kwargs)
        kind = ESNCritic if recipe.critic == "esn" else MixtureCritic
        return kind(trials, seed=reservoirs, **kwargs)
    if recipe.critic == "tiles":
        return TileCodingCritic(trials, TileCoder.sutton_acrobot(), **kwargs)
    if recipe.critic == "table":
        return TableCritic(trials, **kwargs)
    kwargs.setdefault("seed", seed)
    return FNNCritic(trials, **kwargs)
