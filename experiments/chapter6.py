"""Chapter 6's problems and learners as recipes: the Modified Mountain Car and Acrobot, seen
through positions and angles only.

    python -m experiments.chapter6 modified-mountain-car              # ESN_lr, 30 trials
    python -m experiments.chapter6 acrobot --recipe esn-lr esn-lr-thesis --trials 150
    python -m experiments.chapter6 acrobot --integrator rk4 --plots figures/
    python -m experiments.chapter6 acrobot --trials 24 --seed 6000 --change window=20000
    python -m experiments.chapter6 acrobot --trials 24 --seed 6000 --change spectral_radius=0.4

A :class:`Problem` fixes the environment, the ε schedule, the goal shaping, the run length
and the final ε = 0 segment that is scored; a :class:`~experiments.recipes.Recipe` fixes the
learner. :func:`build` makes a trainer of both, :func:`score` turns its goal records into
the thesis's figures (goals per 1000 steps over the final segment, and steps per goal).
Each row also says where its steps per goal went: what they would be had every goal
episode of a trial taken its median length (the policy it settled on, without the refits
that broke it for a while) and its shortest (the best policy it held).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import resource
import time
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path

import torch

from rl.analysis import action_runs, greedy_episodes
from rl.critics import ESNCritic, FNNCritic, TileCoder, TileCodingCritic, VotingCritic
from rl.envs import Acrobot, ModifiedMountainCar
from rl.metrics import compare, settled_steps_per_goal
from rl.optimal import acrobot_minimum_time, modified_mountain_car_optimum
from rl.schedules import (
    ACROBOT_EPSILON,
    ACROBOT_HEIGHT,
    MODIFIED_MOUNTAIN_CAR_EPSILON,
    MODIFIED_MOUNTAIN_CAR_GOAL_STEPS,
    PiecewiseConstant,
)
from rl.trainers import Exploration

from .recipes import PRECONDITIONED, TRAINERS, Recipe, change_label, changed, parse_change
from .workers import cores, worker_pool


@dataclass(frozen=True)
class Problem:
    """One of chapter 6's experiments.

    Attributes:
        make: ``make(trials, seed, observe, **env_kwargs) -> env``.
        epsilon: the ε schedule. shaping: ``{attribute: schedule}`` of goal shaping.
        steps: the run's length; scored: the steps at its end that are scored (ε = 0 and the
            final goal throughout).
    """

    make: object
    epsilon: PiecewiseConstant
    shaping: dict
    steps: int
    scored: int
    observation_size: int
    env_kwargs: dict = field(default_factory=dict)

    def scaled(self, factor: float) -> Problem:
        """Every switch point, the run and the scored segment ``factor`` times as long
        (whole thousands of steps for the last two): a quick run through the same stages."""
        return dataclasses.replace(
            self,
            epsilon=self.epsilon.scaled(factor),
            shaping={k: v.scaled(factor) for k, v in self.shaping.items()},
            steps=1000 * max(1, round(self.steps * factor / 1000)),
            scored=1000 * max(1, round(self.scored * factor / 1000)),
        )


def _mmcp(trials, seed, observe, **kwargs):
    return ModifiedMountainCar(trials, seed=seed, observe=observe, **kwargs)


def _acrobot(trials, seed, observe, **kwargs):
    observe = "full" if observe == "full" else "angles"
    return Acrobot(trials, seed=seed, observe=observe, angle_convention="thesis", **kwargs)


PROBLEMS = {
    # ch. 6.1.3: start (1.572, 0); T_goal 3 → 10; ε 0.8 → 0 by 110k. T_goal reaches 10 at
    # 140k, so the run goes on to 155k and its last 15k steps (ε = 0, T_goal = 10) are scored.
    "modified-mountain-car": Problem(
        make=_mmcp,
        epsilon=MODIFIED_MOUNTAIN_CAR_EPSILON,
        shaping={"goal_steps": MODIFIED_MOUNTAIN_CAR_GOAL_STEPS},
        steps=155_000,
        scored=15_000,
        observation_size=1,
    ),
    # ch. 6.2.3–6.2.4: dead hang; goal height 0.5 → 1.0 by 95k; ε 0.8 → 0 at 150k; episodes
    # capped at 5000 steps; the last 20k steps (ε = 0, height 1) are scored.
    "acrobot": Problem(
        make=_acrobot,
        epsilon=ACROBOT_EPSILON,
        shaping={"height": ACROBOT_HEIGHT},
        steps=170_000,
        scored=20_000,
        observation_size=2,
    ),
}

# The thesis's leaky-integrator reservoir (ch. 5.1.3: C = 0.44, a = 0.9) at each problem's Δt.
LEAKY = {"modified-mountain-car": 0.05, "acrobot": 0.2}


def thesis_esn_lr(problem: str, hidden_size: int, horizon: int) -> Recipe:
    """ESN_lr as chapter 6 describes it: the chapter-5 reservoir (leaky, C = 0.44, a = 0.9,
    Δt of the problem), features [u, x, u², x²], per-step random actions, random-action rows
    left out, plain least squares, refit every 1000 steps on a sliding 20k window."""
    return Recipe(
        critic="esn",
        trainer="finite-horizon",
        observe="position",
        epsilon=None,
        hold=1,
        critic_kwargs=dict(
            hidden_size=hidden_size, time_constant=0.44, decay=0.9, dt=LEAKY[problem]
        ),
        trainer_kwargs=dict(
            horizon=horizon, window=20_000, window_shape="sliding", fit_every=1000, ridge=0.0
        ),
    )


def our_esn_lr(problem: str, hidden_size: int, horizon: int) -> Recipe:
    """The chapter-5 improvements on top: random actions held U{1..5} steps, the echo state
    started at rest under the first observation, random-action rows kept, ridge 1e-6 on
    standardised features."""
    return thesis_esn_lr(problem, hidden_size, horizon).but(
        hold=5,
        critic_kwargs=dict(episode_start="rest"),
        trainer_kwargs=dict(ridge=1e-6, standardize=True, fit_random=True),
    )


PACKED = dict(statistics="packed", row_dtype=torch.float32)
# both problems' window since round 20 (Acrobot's since round 19): every refit weighs the older
# statistics by λ = 1 − 1000 / 15000, the weights summing to 15k rows
EXPONENTIAL_15K = dict(window=15_000, window_shape="exponential")
# greedy readout selection (FiniteHorizonTrainer(select_readouts=True))
SELECT = dict(select_readouts=True)
SELECT_BACKOFF = dict(select_readouts="backoff")  # and its backoff


def nn_sarsa(observe: str, observation_size: int) -> Recipe:
    """NN₅₀ with SARSA (rate 1, γ 0.99, held exploration): two frames of the positions
    (``observe="position"``, starting at rest) or the full state."""
    frames = dict(frames=2, episode_start="rest") if observe == "position" else {}
    return Recipe(
        critic="fnn",
        trainer="sarsa",
        observe=observe,
        epsilon=None,
        hold=5,
        critic_kwargs=dict(hidden_size=50, observation_size=observation_size, **frames),
        trainer_kwargs=dict(rate=1.0, gamma=0.99, skip_random=False),
    )


# Spectral radius 0.4, input scale 0.07 and leak rate 0.4 (C = 0.125 at Δt = 0.05) instead
# of the thesis's 0.9, 0.14 and 0.114 (C = 0.44). Round 14 screened radius and leak on 48
# reservoir draws of tuning seeds 2000 … 5000 (experiments.reservoir_screen), +4.3 goals per
# 1000 steps at α = 0.5, C = 0.2 (``esn-lr-r0.5``); round 15 the input scale with them, on 72
# draws of seeds 6000 … 9000, +1.4 over that. Round 17: a 40k window instead of the
# thesis's 20k, +1.0 and +1.6 goals per 1000 steps on 48 trials each of tuning seeds 6000 and
# 7000 (10k and 80k worse). Round 20: an exponential window of 15k rows (λ = 0.933, as
# Acrobot's) instead of the sliding 40k, ahead on 24 tuning trials each of seeds 6000 and 7000
# (+1.41, +0.39; round 19) and on 48 each of fresh tuning seeds 8000 and 9000 (+1.05, +1.10;
# together +1.08 ± 0.47, p = 0.025), and a sixth of the memory. Round 21: random actions
# held U{1 … 10} steps instead of U{1 … 5} (held ones are what finds the goal), +2.54 ± 0.70
# and +1.33 ± 0.70 goals per 1000 steps on 48 trials each of tuning seeds 8000 and 9000:
# with the shorter hold 13 of each 48 never reached the goal, with the longer none did
# (U{1 … 20} level with U{1 … 10}; horizons 100 and 300 and ridges 1e-4 and 1e-8 not ahead).
# Before round 14 every MMCP recipe below ran the thesis's reservoir (``esn-lr-r0.9``), in
# round 14 ``esn-lr-r0.5``'s, before round 17 the 20k window (``esn-lr-w20k``), in rounds
# 17–19 the sliding 40k (``esn-lr-w40k``), before round 21 the hold U{1 … 5}
# (``esn-lr-hold5``; RESULTS.md says which rows ran which).
MMCP_ESN_LR_R09 = our_esn_lr("modified-mountain-car", 200, 150)
MMCP_ESN_LR_R05 = MMCP_ESN_LR_R09.but(critic_kwargs=dict(spectral_radius=0.5, time_constant=0.2))
MMCP_ESN_LR_W20K = MMCP_ESN_LR_R09.but(
    critic_kwargs=dict(spectral_radius=0.4, input_scale=0.07, time_constant=0.125)
)
MMCP_ESN_LR_W40K = MMCP_ESN_LR_W20K.but(trainer_kwargs=dict(window=40_000))
MMCP_ESN_LR_HOLD5 = MMCP_ESN_LR_W20K.but(trainer_kwargs=EXPONENTIAL_15K)
MMCP_ESN_LR = MMCP_ESN_LR_HOLD5.but(hold=10)


# Spectral radius 0.5 and input scale 0.07 instead of the thesis's 0.9 and 0.14. Round 14
# screened the radius on 36 reservoir draws of tuning seeds 1000, 2000 and 3000
# (experiments.reservoir_screen), +2.0 goals per 1000 steps at 0.6 (``esn-lr-r0.6``), the
# spread of the trials halved; round 15 the input scale with it, on 48 draws of seeds
# 6000 … 9000, +0.9 over that. Round 17: a 40k window instead of the thesis's 20k (chapter
# 5's Mountain Car critic already fits on 50k), +1.5 goals per 1000 steps on 24 trials of
# tuning seed 6000 (80k level with 40k). Before round 14 every Acrobot recipe below ran at
# 0.9 (``esn-lr-r0.9``), in round 14 at 0.6, before round 17 on the 20k window
# (``esn-lr-w20k``; RESULTS.md says which rows ran which). Round 19: an exponential window
# instead of the sliding one — every refit weighs the older statistics by λ = 0.9333, the
# weights summing to 15k rows (``window_shape="exponential"``) — +0.6 and +1.8 goals per 1000
# steps on 24 trials each of tuning seeds 6000 and 7000 (λ of 10k, 20k and 25k rows behind,
# 40k worse than sliding), and a seventh of the memory; round 17's is ``esn-lr-w40k``. Round
# 20 screened eleven one-knob changes on the same tuning trials (refits every 500 steps,
# horizon 100, radius 0.4, hold U{1..10}, the action's input ×4 and ×0.5, dense input
# weights, recurrent density 0.1, normal weights, leak rates 0.3 and 0.7): none ahead on both
# seeds, six behind on both (RESULTS.md).
ACROBOT_ESN_LR_R09 = our_esn_lr("acrobot", 400, 200).but(trainer_kwargs=PACKED)
ACROBOT_ESN_LR_R06 = ACROBOT_ESN_LR_R09.but(critic_kwargs=dict(spectral_radius=0.6))
ACROBOT_ESN_LR_W20K = ACROBOT_ESN_LR_R09.but(
    critic_kwargs=dict(spectral_radius=0.5, input_scale=0.07)
)
ACROBOT_ESN_LR_W40K = ACROBOT_ESN_LR_W20K.but(trainer_kwargs=dict(window=40_000))
ACROBOT_ESN_LR = ACROBOT_ESN_LR_W20K.but(trainer_kwargs=EXPONENTIAL_15K)


# Acrobot's voting members of N = 100 on the single critic's reservoir. Round 16 screened
# their spectral radius 0.4 … 0.8 (and σ_in 0.05, λ 0.7) on 48 agents of tuning seeds
# 6000 … 9000: level within ±0.5 goals per 1000 steps, 0.7 ahead by +0.54 (Wilcoxon p =
# 0.03), which 150 agents did not confirm (+0.02 ± 0.16; ``esn-lr-vote10-n100-r0.7``).
# ``esn-lr-vote10-n100-mixed`` gives each agent two members of each radius screened: level
# with the recipe on 48 tuning agents (+0.19 ± 0.31, p = 0.53; RESULTS.md). Round 17: random
# actions held U{1, 2} steps instead of U{1 … 5}, on the single critic's 40k window, +1.3
# goals per 1000 steps on 24 agents of tuning seed 6000 (held U{1, 2} alone +1.1 on 24 of
# seed 7000); before round 17 the voting recipes ran the 20k window and hold 5
# (``esn-lr-vote10-n100-w20k``).
ACROBOT_MIXED_RADII = (0.4, 0.5, 0.6, 0.7, 0.8) * 2


def vote(recipe: Recipe, population: int, **critic_kwargs) -> Recipe:
    """Agents of ``population`` critics of ``recipe`` voting (``critic_kwargs`` of
    :meth:`rl.critics.VotingCritic.of_esn_critics`: members' settings, rule, electors)."""
    return recipe.but(critic="esn-vote", critic_kwargs=dict(population=population, **critic_kwargs))


RECIPES = {
    "modified-mountain-car": {
        "esn-lr": MMCP_ESN_LR,
        "esn-lr-r0.9": MMCP_ESN_LR_R09,
        "esn-lr-r0.5": MMCP_ESN_LR_R05,
        "esn-lr-w20k": MMCP_ESN_LR_W20K,
        "esn-lr-w40k": MMCP_ESN_LR_W40K,
        "esn-lr-hold5": MMCP_ESN_LR_HOLD5,
        # a refit is kept only if its first greedy episode (no random action) is no longer
        # than the readout it replaced took (rl.trainers.selection)
        "esn-lr-select": MMCP_ESN_LR.but(trainer_kwargs=SELECT),
        "esn-lr-select-backoff": MMCP_ESN_LR.but(trainer_kwargs=SELECT_BACKOFF),
        "esn-lr-thesis": thesis_esn_lr("modified-mountain-car", 200, 150),
        # agents of P ESN_lr critics voting on each action (ch. 4.7's proposal)
        "esn-lr-vote5": vote(MMCP_ESN_LR, 5),
        "esn-lr-vote10": vote(MMCP_ESN_LR, 10),
        # ten members of half the size (N = 100, 206 features): a quarter of the statistics
        # and refits each, for issue 16's cost target
        "esn-lr-vote10-n100": vote(MMCP_ESN_LR, 10, hidden_size=100),
        # the same with random actions held U{1 … 5} (scored in round 20; U{1 … 10} screened
        # level for the members, −0.15 ± 0.64 on 24 tuning agents)
        "esn-lr-vote10-n100-hold5": vote(MMCP_ESN_LR_HOLD5, 10, hidden_size=100),
        # the same on the 20k window (scored in round 16; the 40k window screened level for
        # the members, +0.46 ± 0.59 on 24 tuning agents)
        "esn-lr-vote10-n100-w20k": vote(MMCP_ESN_LR_W20K, 10, hidden_size=100),
        # the same on the sliding 40k window (the recipe in rounds 17–19, screened only)
        "esn-lr-vote10-n100-w40k": vote(MMCP_ESN_LR_W40K, 10, hidden_size=100),
        # twenty such members: no better than ten (30 agents, paired, p = 0.52; RESULTS.md)
        "esn-lr-vote20-n100": vote(MMCP_ESN_LR, 20, hidden_size=100),
        # the same agents acting on their members' mean Q, or on the majority of the k
        # members that fit the agent's returns best: both vote worse than the plain
        # majority (RESULTS.md, "how the members' votes are counted")
        "esn-lr-vote10-n100-mean": vote(MMCP_ESN_LR, 10, hidden_size=100, rule="mean"),
        "esn-lr-vote10-n100-fit1": vote(MMCP_ESN_LR, 10, hidden_size=100, rule="fit", electors=1),
        "esn-lr-vote10-n100-fit5": vote(MMCP_ESN_LR, 10, hidden_size=100, rule="fit", electors=5),
        # the same critic under the TD trainers of chapter 5 (experiments.recipes)
        "esn-lstd": MMCP_ESN_LR.with_trainer(
            "lstd", gamma=1.0, trace_decay=0.9, window=20_000, ridge=1e-6, standardize=True
        ),
        "esn-sarsa-lambda": MMCP_ESN_LR.with_trainer("sarsa", trace_decay=0.9, **PRECONDITIONED),
        "nn-2frame": nn_sarsa("position", 1),
        "nn-full": nn_sarsa("full", 2),
    },
    "acrobot": {
        # 808 features: an exponential window (or, for a sliding one, float32-packed blocks)
        # and float32 rows keep 150 trials in memory
        "esn-lr": ACROBOT_ESN_LR,
        "esn-lr-w40k": ACROBOT_ESN_LR_W40K,
        "esn-lr-select": ACROBOT_ESN_LR.but(trainer_kwargs=SELECT),
        "esn-lr-select-backoff": ACROBOT_ESN_LR.but(trainer_kwargs=SELECT_BACKOFF),
        "esn-lr-r0.9": ACROBOT_ESN_LR_R09,
        "esn-lr-r0.6": ACROBOT_ESN_LR_R06,
        "esn-lr-w20k": ACROBOT_ESN_LR_W20K,
        # probes of what bounds the best trials (RESULTS.md, round 16): twice the reservoir
        # (1608 features; worse on 24 tuning trials) and returns over h = 300 (level)
        "esn-lr-n800": ACROBOT_ESN_LR_W20K.but(critic_kwargs=dict(hidden_size=800)),
        "esn-lr-h300": ACROBOT_ESN_LR_W20K.but(trainer_kwargs=dict(horizon=300)),
        "esn-lr-thesis": thesis_esn_lr("acrobot", 400, 200).but(trainer_kwargs=PACKED),
        # the same with each block's products in float32 on centred rows: 17 % faster, but
        # it learns worse (150 trials at radius 0.9: 5.88 against 7.18 goals per 1000
        # steps, p = 4e-5)
        "esn-lr-f32": ACROBOT_ESN_LR.but(trainer_kwargs=dict(product_dtype=torch.float32)),
        # agents of 10 voting ESN_lr critics: 15 agents are the 150 reservoirs of a 150-trial
        # esn-lr run (agent b's members are its trials 10b … 10b + 9)
        "esn-lr-vote10": vote(ACROBOT_ESN_LR, 10),
        # ten members of half the size (N = 200, 408 features): a quarter of the statistics
        "esn-lr-vote10-n200": vote(ACROBOT_ESN_LR, 10, hidden_size=200),
        # members of a quarter of the size (N = 100, 208 features), ten or twenty of them:
        # 1.28x and 1.99x the cost of one critic; 150 agents of ten 121.5 steps per goal
        # against one critic's 141.8, twenty no better than ten (RESULTS.md, round 11)
        # (on round 17's sliding 40k window, where it was screened and scored)
        "esn-lr-vote10-n100": vote(ACROBOT_ESN_LR_W40K.but(hold=2), 10, hidden_size=100),
        "esn-lr-vote10-n100-w20k": vote(ACROBOT_ESN_LR_W20K, 10, hidden_size=100),
        "esn-lr-vote20-n100": vote(ACROBOT_ESN_LR, 20, hidden_size=100),
        "esn-lr-vote10-n100-r0.7": vote(
            ACROBOT_ESN_LR_W20K, 10, hidden_size=100, spectral_radius=0.7
        ),
        "esn-lr-vote10-n100-mixed": vote(
            ACROBOT_ESN_LR_W20K,
            10,
            hidden_size=100,
            member_settings=dict(spectral_radius=ACROBOT_MIXED_RADII),
        ),
        "nn-2frame": nn_sarsa("position", 2),
        "nn-full": nn_sarsa("full", 4),
        # Sutton (1996): full state, 48 tilings, SARSA(λ 0.9) with replacing traces,
        # α 0.2, γ 1, greedy on the optimistic Q₀ = 0 (ε = 0 throughout)
        "cmac": Recipe(
            critic="tiles",
            trainer="sarsa",
            observe="full",
            epsilon=(0.0,),
            critic_kwargs=dict(),
            trainer_kwargs=dict(rate=0.2, gamma=1.0, trace_decay=0.9, traces="replacing"),
        ),
    },
}


@dataclass
class Run:
    trainer: object
    problem: Problem

    def train(self, checkpoint=None, checkpoint_every=None) -> tuple[torch.Tensor, float]:
        """Train the whole schedule: (goal records (steps // 1000, B), wall seconds)."""
        start = time.perf_counter()
        kwargs = (
            {}
            if checkpoint is None
            else dict(checkpoint=checkpoint, checkpoint_every=checkpoint_every)
        )
        records = self.trainer.run(self.problem.steps, (), self.problem.shaping, **kwargs)
        return records, time.perf_counter() - start


def build(
    problem_name: str,
    recipe: Recipe,
    trials: int,
    *,
    seed: int = 0,
    writer=None,
    env_kwargs: dict | None = None,
    scale: float = 1.0,
    reservoir_seed: int | list[int] | None = None,
    stream_seed: list[int] | None = None,
) -> Run:
    """The trainer of ``recipe`` on ``problem_name`` for ``trials`` trials; ``scale``
    shortens the schedule (:meth:`Problem.scaled`). ESN critics' reservoirs are seeded by
    ``reservoir_seed`` where it is given (an int, or one seed per trial; a voting agent's
    seed gives its members' seeds), by ``seed`` otherwise. ``stream_seed`` (one per trial)
    seeds the trainer's streams (exploration and tie-breaks) instead of ``seed``: trial b's
    are then those of a trial seeded ``stream_seed[b]`` (the environment's stay ``seed``'s;
    both problems start from one fixed state, so they draw nothing that matters)."""
    problem = PROBLEMS[problem_name].scaled(scale)
    env = problem.make(trials, seed, recipe.observe, **(env_kwargs or {}))
    kwargs = dict(recipe.critic_kwargs)
    if recipe.critic in ("esn", "esn-vote"):
        kwargs.setdefault("observation_size", problem.observation_size)
        if kwargs.get("episode_start") == "rest" and problem.observation_size == 1:
            x0 = float(env.observation[0, 0])  # one start state: a two-point table around it
            kwargs["rest_grid"] = (x0 - 1e-3, x0 + 1e-3, 2)
        seeds = seed if reservoir_seed is None else reservoir_seed
        if recipe.critic == "esn":
            critic = ESNCritic(trials, seed=seeds, **kwargs)
        else:  # P members per agent, member p of agent b seeded (seeds + b)·P + p
            P = kwargs.pop("population")
            critic = VotingCritic.of_esn_critics(trials, P, seed=seeds, **kwargs)
    elif recipe.critic == "tiles":
        critic = TileCodingCritic(trials, TileCoder.sutton_acrobot(), **kwargs)
    else:
        critic = FNNCritic(trials, seed=seed, **kwargs)
    # the problem's ε schedule, or the recipe's own constant ε (a one-value tuple)
    epsilon = problem.epsilon if recipe.epsilon is None else PiecewiseConstant(recipe.epsilon, ())
    trainer = TRAINERS[recipe.trainer](
        env,
        critic,
        Exploration(epsilon, hold=recipe.hold),
        seed=seed if stream_seed is None else stream_seed,
        writer=writer,
        **recipe.trainer_kwargs,
    )
    return Run(trainer, problem)


@dataclass
class Score:
    """Goals per 1000 steps over the scored segment, per trial, and the thesis's figures."""

    ept: torch.Tensor  # (B,)

    @property
    def mean(self) -> float:
        return float(self.ept.mean())

    @property
    def best_tenth(self) -> float:
        k = max(1, round(0.1 * len(self.ept)))
        return float(self.ept.topk(k).values.mean())

    @property
    def best(self) -> float:
        return float(self.ept.max())

    @staticmethod
    def steps_per_goal(ept: float) -> float:
        return 1000.0 / ept if ept > 0 else float("inf")


def score(records: torch.Tensor, problem: Problem) -> Score:
    """Mean goals per 1000 steps over the last ``problem.scored`` steps, per trial."""
    segment = problem.scored // 1000
    return Score(records[-segment:].double().mean(0))


# ch. 6.1.3 and 6.2.4, in steps per goal over the final segment
THESIS = {
    "modified-mountain-car": dict(mean=500.0, best_tenth=62.5, best=28.6),
    "acrobot": dict(mean=188.7, best_tenth=152.2, best=109.0, best_episode=87),
}


def yardstick(problem_name: str, env_kwargs: dict) -> dict:
    """The minimum steps per goal of the same dynamics at the final goal: value iteration
    with the goal counter as a state (MMCP), a beam search (Acrobot)."""
    if problem_name == "modified-mountain-car":
        final = PROBLEMS[problem_name].shaping["goal_steps"].values[-1]
        report = modified_mountain_car_optimum(150, goal_steps=final, **env_kwargs)
        return dict(steps=report.mean_steps, method=f"value iteration 150², T_goal {final}")
    # measured: 63 steps (semi-implicit), 60 (RK4), the least of five grid × beam settings
    report = acrobot_minimum_time(1.0, beam=10_000, resolution=0.1, **env_kwargs)
    runs = action_runs(torch.tensor(report.actions)[:, None])  # its runs of one torque
    return dict(
        steps=report.steps, method="beam search (cells 0.1 rad, beam 10⁴)", runs=int(runs[0])
    )


# greedy episodes from the start after training, for the policy trees (Fig. 6.4, 6.7)
EPISODE_CAP = {"modified-mountain-car": 1000, "acrobot": 2000}
STATE_NAMES = {"modified-mountain-car": ("x", "ẋ"), "acrobot": ("θ₁", "θ₂")}


def train_and_score(run: Run) -> tuple[Score, torch.Tensor, list[list[int]], float]:
    """A run's whole schedule, its shortest goal episode (``trainer.shortest_goal_episode``)
    and its goal episodes measured over the scored segment only: (the segment's
    :class:`Score`, the goal records, each trial's goal-episode lengths there, seconds)."""
    trainer, problem = run.trainer, run.problem
    start = time.perf_counter()
    trainer.run(problem.steps - problem.scored, (), problem.shaping)
    trainer.shortest_goal_episode.zero_()
    segment = trainer.record_episodes()
    records = trainer.run(problem.steps, (), problem.shaping)
    seconds = time.perf_counter() - start
    return score(records, problem), records, segment.per_trial(goals_only=True), seconds


def run_row(
    problem_name,
    recipe_name,
    trials,
    seed,
    env_kwargs,
    scale=1.0,
    episodes=False,
    changes=(),
    threads=None,
):
    """One recipe's whole schedule; the shortest goal episode and every goal episode's length
    (``goal_episodes``, per trial, and what they make of the steps per goal: ``settled``,
    :func:`rl.metrics.settled_steps_per_goal`) are measured over the scored segment only.
    Peak resident memory is this process's (one row per process). With ``episodes``, each
    trained trial then runs one greedy episode from the start state (its actions, and the
    states of the three best trials, go into the result). ``changes``: ``(name, value)``
    pairs applied to the recipe (``--change``, :func:`experiments.recipes.changed`); the
    row is then named by them too."""
    if threads is not None:
        torch.set_num_threads(threads)
    recipe = changed(RECIPES[problem_name][recipe_name], dict(changes), recipe_name)
    run = build(problem_name, recipe, trials, seed=seed, env_kwargs=env_kwargs, scale=scale)
    result, records, goal_episodes, seconds = train_and_score(run)
    shortest = run.trainer.shortest_goal_episode
    greedy = None
    if episodes:
        found = greedy_episodes(run.trainer.critic, run.trainer.env, EPISODE_CAP[problem_name])
        longest = int(found.lengths.max())
        best = result.ept.argsort(descending=True)[:3].tolist()
        greedy = dict(
            actions=found.actions[:longest].tolist(),
            lengths=found.lengths.tolist(),
            best_trials=best,
            best_states=found.states[:longest, best].tolist(),
        )
    selection = run.trainer.selection
    return dict(
        recipe=change_label(recipe_name, dict(changes)),
        trials=trials,
        seed=seed,
        episodes=greedy,
        # per trial, the refits kept and rejected (recipes that select readouts)
        selection=None
        if selection is None
        else dict(accepted=selection.accepted.tolist(), rejected=selection.rejected.tolist()),
        goal_episodes=goal_episodes,
        settled=settled_steps_per_goal(goal_episodes),
        ept=result.ept.tolist(),
        records=records.tolist(),
        mean=result.mean,
        best_tenth=result.best_tenth,
        best=result.best,
        best_episode=int(shortest[shortest > 0].min()) if bool((shortest > 0).any()) else None,
        seconds=seconds,
        peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    )


def policy_figures(problem_name: str, results, directory) -> list[Path]:
    """Each recipe's policy tree from the start state and its best trials' paths."""
    from rl.plots import _pyplot, policy_tree_figure, state_trajectories

    plt = _pyplot()

    paths = []
    for r in results:
        found = r["episodes"]
        actions, lengths = torch.tensor(found["actions"]), torch.tensor(found["lengths"])
        states = torch.tensor(found["best_states"])
        stem = Path(directory) / f"{problem_name}-{r['recipe']}"
        figures = {
            "policy-tree": policy_tree_figure(actions, lengths, ["−1", "0", "+1"]),
            "trajectories": state_trajectories(
                states,
                lengths[found["best_trials"]],
                range(states.shape[1]),
                STATE_NAMES[problem_name],
                labels=[f"trial {b}" for b in found["best_trials"]],
            ),
        }
        stem.parent.mkdir(parents=True, exist_ok=True)
        for name, figure in figures.items():
            paths.append(stem.with_name(f"{stem.name}-{name}.png"))
            figure.savefig(paths[-1], dpi=120)
            plt.close(figure)
    return paths


def run_rows(rows, workers: int, shards: int | None = None):
    """Each row in a fresh process (so that its peak memory is its own), ``workers`` at a
    time; results as they finish. Each row's trials are split into ``shards`` (default:
    the workers left over per row) by :func:`shard_row`, run ``workers`` at a time and
    merged (:func:`merge_shards`): trial b seeded s runs exactly as one trial seeded s + b,
    so the merged row equals the unsplit one. More shards than workers bound a row's
    memory: only ``workers`` shards are resident at once."""
    threads = max(1, cores() // workers)
    if shards is None:
        shards = max(1, workers // max(1, len(rows)))
    with worker_pool(workers, max_tasks_per_child=1) as pool:
        start = time.perf_counter()
        split = [shard_row(row, shards) for row in rows]
        futures = {
            pool.submit(run_row, *part, threads): i
            for i, parts in enumerate(split)
            for part in parts
        }
        done: dict[int, list] = {}
        for future in as_completed(futures):
            i = futures[future]
            done.setdefault(i, []).append(future.result())
            if len(done[i]) == len(split[i]):
                yield merge_shards(done.pop(i), workers, time.perf_counter() - start)


def shard_row(row: tuple, shards: int) -> list[tuple]:
    """A row's trials (its third field) as up to ``shards`` contiguous runs, each with its
    seed (the fourth) moved to its first trial."""
    trials, seed = row[2], row[3]
    bounds = [trials * k // shards for k in range(shards + 1)]
    return [
        (*row[:2], hi - lo, seed + lo, *row[4:]) for lo, hi in itertools.pairwise(bounds) if hi > lo
    ]


def merge_shards(parts: list[dict], workers: int | None = None, wall: float = 0.0) -> dict:
    """One row's result from its shards' (in any order): trials in seed order, the scores of
    all of them, and what the machine spent. With no more shards than ``workers`` (default:
    all side by side) the time is the slowest shard's and the memory the sum of their peaks
    (what the machine held); with more, the time is ``wall`` (from the start of
    :func:`run_rows` to the row's last shard: with several rows, their shards share the
    workers) and the memory the sum of the ``workers`` largest peaks, a bound on what was
    held at once."""
    concurrent = len(parts) if workers is None else min(workers, len(parts))
    if len(parts) == 1:
        return parts[0]
    parts = sorted(parts, key=lambda r: r["seed"])
    ept = torch.tensor([e for r in parts for e in r["ept"]], dtype=torch.float64)
    result = Score(ept)
    episodes = [r["best_episode"] for r in parts if r["best_episode"] is not None]
    goal_episodes = [lengths for r in parts for lengths in r["goal_episodes"]]
    merged = dict(
        parts[0],
        trials=len(ept),
        ept=ept.tolist(),
        records=torch.cat([torch.tensor(r["records"]) for r in parts], 1).tolist(),
        goal_episodes=goal_episodes,
        settled=settled_steps_per_goal(goal_episodes),
        mean=result.mean,
        best_tenth=result.best_tenth,
        best=result.best,
        best_episode=min(episodes) if episodes else None,
        seconds=max(r["seconds"] for r in parts) if concurrent == len(parts) else wall,
        peak_rss_gb=sum(sorted(r["peak_rss_gb"] for r in parts)[-concurrent:]),
        shards=len(parts),
    )
    if parts[0].get("selection") is not None:
        merged["selection"] = {
            k: [n for r in parts for n in r["selection"][k]] for k in ("accepted", "rejected")
        }
    if parts[0]["episodes"] is not None:
        merged["episodes"] = _merge_episodes(parts)
    return merged


def _merge_episodes(parts: list[dict]) -> dict:
    """The shards' greedy episodes as one: actions padded to the longest (lengths mark the
    valid steps), the three best trials over all shards."""
    longest = max(len(r["episodes"]["actions"]) for r in parts)
    actions, lengths, candidates = [], [], []
    offset = 0
    for r in parts:
        found = r["episodes"]
        a = torch.tensor(found["actions"], dtype=torch.int64).reshape(-1, r["trials"])
        actions.append(torch.cat([a, a.new_zeros(longest - len(a), a.shape[1])]))
        lengths += found["lengths"]
        for k, b in enumerate(found["best_trials"]):
            states = [step[k] for step in found["best_states"]]
            candidates.append((r["ept"][b], offset + b, states))
        offset += r["trials"]
    best = sorted(candidates, key=lambda c: -c[0])[:3]
    steps = max(len(c[2]) for c in best)
    padded = [c[2] + [c[2][-1]] * (steps - len(c[2])) for c in best]
    return dict(
        actions=torch.cat(actions, 1).tolist(),
        lengths=lengths,
        best_trials=[c[1] for c in best],
        best_states=[[p[t] for p in padded] for t in range(steps)],
    )


HEADER = (
    f"{'recipe':>14} {'trials':>6}   steps per goal: {'mean':>7} {'best 10%':>8} {'best':>6}"
    f"   ×minimum: {'mean':>5} {'10%':>5} {'best':>5}  {'episode':>7} {'time (s)':>8} "
    f"{'RSS GB':>6}"
)


def print_row(r: dict, minimum: float) -> None:
    spg = [Score.steps_per_goal(r[k]) for k in ("mean", "best_tenth", "best")]
    episode = "—" if r["best_episode"] is None else r["best_episode"]
    print(
        f"{r['recipe']:>14} {r['trials']:>6}   {'':>15} {spg[0]:>7.1f} {spg[1]:>8.1f} "
        f"{spg[2]:>6.1f}   {'':>9} {spg[0] / minimum:>5.2f} {spg[1] / minimum:>5.2f} "
        f"{spg[2] / minimum:>5.2f}  {episode:>7} {r['seconds']:>8.0f} {r['peak_rss_gb']:>6.2f}",
        flush=True,
    )


def print_settled(r: dict) -> None:
    """Where the row's steps per goal went (:func:`rl.metrics.settled_steps_per_goal`)."""
    settled = r["settled"]
    print(
        f"{r['recipe']}: {Score.steps_per_goal(r['mean']):.1f} steps per goal; had every goal "
        f"episode taken its trial's median length, {settled['median']:.1f}; its shortest, "
        f"{settled['shortest']:.1f}"
    )


def print_selection(r: dict) -> None:
    """How many refits were judged by a greedy episode and kept (:mod:`rl.trainers.selection`)."""
    if r.get("selection") is None:
        return
    kept, rejected = sum(r["selection"]["accepted"]), sum(r["selection"]["rejected"])
    print(
        f"{r['recipe']}: of the refits judged by a greedy episode, {kept} kept and {rejected} "
        f"rejected ({kept / max(1, r['trials']):.1f} and {rejected / max(1, r['trials']):.1f} "
        "per trial)"
    )


def print_greedy_episodes(r: dict, minimum: dict, cap: int) -> None:
    """The best trials' greedy episodes after training: their steps and runs of one action
    (a bang-bang swing-up makes about one per half swing), and the fewest runs of the
    episodes that reached the goal within ``cap`` steps, beside the yardstick's path."""
    found = r["episodes"]
    lengths = torch.tensor(found["lengths"])
    runs = action_runs(torch.tensor(found["actions"]), lengths)
    best = ", ".join(
        f"trial {b} {int(lengths[b])} steps in {int(runs[b])} runs" for b in found["best_trials"]
    )
    reached = lengths < cap
    fewest = ""
    if bool(reached.any()):
        least = runs[reached].min()
        few = lengths[reached & (runs == least)]
        fewest = (
            f"; of the {int(reached.sum())} at the goal, the fewest runs, {int(least)}, in "
            f"{len(few)} ({int(few.min())}–{int(few.max())} steps)"
        )
    path = ""
    if "runs" in minimum:  # a search's path (value iteration has none)
        path = f"; the yardstick's path {minimum['steps']} steps in {minimum['runs']} runs"
    print(f"{r['recipe']}: greedy episodes of the best trials: {best}{fewest}{path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", choices=list(PROBLEMS))
    parser.add_argument("--recipe", nargs="+", default=["esn-lr"])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--shards",
        type=int,
        default=None,
        help="split each row's trials into this many processes, --workers at a time "
        "(default: the workers per row); more shards than workers bound the memory",
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="schedule length as a fraction of the thesis's"
    )
    parser.add_argument(
        "--integrator",
        choices=["semi-implicit", "rk4", "explicit"],
        default=None,
        help="Acrobot only (default: the environment's, semi-implicit)",
    )
    parser.add_argument(
        "--change",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="change every recipe's exploration hold, trainer setting (window, window_shape "
        "(sliding or exponential), horizon, fit_every, ridge) or reservoir setting "
        "(spectral_radius, input_scale, time_constant, density, input_density, distribution "
        "(binary, uniform or normal)), e.g. --change window=40000; repeatable",
    )
    parser.add_argument("--json", default=None)
    parser.add_argument("--plots", default=None, help="write learning-curve figures here")
    args = parser.parse_args()
    try:
        changes = tuple(parse_change(text) for text in args.change)
    except ValueError as error:
        parser.error(str(error))
    for name in args.recipe:
        if name not in RECIPES[args.problem]:
            parser.error(f"--recipe {name!r}: choose from {list(RECIPES[args.problem])}")
        try:
            changed(RECIPES[args.problem][name], dict(changes), f"--recipe {name}")
        except ValueError as error:
            parser.error(str(error))
    if args.shards is not None and args.shards < 1:
        parser.error(f"--shards must be at least 1, got {args.shards}")
    if args.integrator is not None and args.problem != "acrobot":
        parser.error("--integrator applies to acrobot only")
    env_kwargs = {} if args.integrator is None else dict(integrator=args.integrator)

    minimum = yardstick(args.problem, env_kwargs)
    thesis = THESIS[args.problem]
    print(f"{args.problem}: minimum {minimum['steps']} steps per goal ({minimum['method']})")
    print(
        f"thesis (its own simulator): mean {thesis['mean']}, best 10 % {thesis['best_tenth']},"
        f" best {thesis['best']} steps per goal\n\n" + HEADER
    )
    rows = [
        (
            args.problem,
            name,
            args.trials,
            args.seed,
            env_kwargs,
            args.scale,
            bool(args.plots),
            changes,
        )
        for name in args.recipe
    ]
    labels = [change_label(name, dict(changes)) for name in args.recipe]
    results = []
    for r in run_rows(rows, args.workers, args.shards):
        print_row(r, minimum["steps"])
        results.append(r)
    results.sort(key=lambda r: labels.index(r["recipe"]))
    for r in results:
        print_settled(r)
        print_selection(r)
    for a, b in itertools.pairwise(results):
        c = compare(torch.tensor(a["ept"]), torch.tensor(b["ept"]))
        print(
            f"{a['recipe']} − {b['recipe']}: {c['difference']:+.2f} goals/1000 steps "
            f"[{c['low']:+.2f}, {c['high']:+.2f}], Mann–Whitney p = {c['mann_whitney_p']:.1e}"
        )
    if args.plots:
        from .plots import learning_curves

        path = learning_curves(
            args.problem,
            results,
            minimum["steps"],
            thesis,
            args.plots,
            suffix="" if args.integrator is None else f"-{args.integrator}",
        )
        print(f"figure: {path}")
        for path in policy_figures(args.problem, results, args.plots):
            print(f"figure: {path}")
        for r in results:
            print_greedy_episodes(r, minimum, EPISODE_CAP[args.problem])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(config=vars(args), minimum=minimum, thesis=thesis, results=results),
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
