"""The Mountain Car learners of chapter 5, as recipes the harnesses share.

A :class:`Recipe` names a critic, a trainer and their settings; :func:`build` turns it into
a ready trainer for B trials. ``RECIPES`` holds the example's defaults (what goes beyond
the thesis is measured by ``experiments.mountain_car_ablation``) and the thesis's literal
recipe. :func:`Recipe.but` changes a few settings, for ablations.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import torch

from rl.critics import ESNCritic, FNNCritic, MixtureCritic, TableCritic, VotingCritic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.schedules import (
    ESN_EPSILON,
    MOUNTAIN_CAR_GOALS,
    NN_EPSILON,
    PiecewiseConstant,
    StagedSchedule,
)
from rl.trainers import Exploration, FiniteHorizonTrainer, LSTDTrainer, SarsaTrainer
from torch_esn.weights import DISTRIBUTIONS

CRITICS = {"table": TableCritic, "fnn": FNNCritic, "esn": ESNCritic, "mixture": MixtureCritic}
TRAINERS = {"sarsa": SarsaTrainer, "finite-horizon": FiniteHorizonTrainer, "lstd": LSTDTrainer}
RESERVOIR_CRITICS = ("esn", "mixture", "esn-vote")  # the critics built on an echo state network


@dataclass(frozen=True)
class Recipe:
    """One learner: which critic and trainer, what it observes, how it explores.

    Attributes:
        critic: ``"table"``, ``"fnn"``, ``"esn"``, ``"mixture"`` or ``"esn-vote"`` (agents
            of ``population`` ESN critics voting, :class:`~rl.critics.VotingCritic`);
            critic_kwargs: its settings.
        trainer: ``"sarsa"``, ``"finite-horizon"`` or ``"lstd"``; trainer_kwargs: its
            settings.
        observe: ``"full"`` (x, ẋ) or ``"position"`` (x).
        epsilon: the ε of each stage of the staged schedule (None: greedy throughout).
        hold: random actions held U{1..hold} steps.
        goal_shaping: the goal at x ≥ 0, then 0.25, then 0.5 (``MOUNTAIN_CAR_GOALS``).
        rest_grid: tabulate the ESN's rest states over the start positions.
    """

    critic: str
    trainer: str
    observe: str
    epsilon: tuple[float, ...] | None
    hold: int = 1
    goal_shaping: bool = False
    rest_grid: bool = False
    critic_kwargs: dict = field(default_factory=dict)
    trainer_kwargs: dict = field(default_factory=dict)

    def but(self, critic_kwargs=None, trainer_kwargs=None, **changes) -> Recipe:
        """This recipe with some settings changed (the kwargs dicts are merged)."""
        return dataclasses.replace(
            self,
            critic_kwargs={**self.critic_kwargs, **(critic_kwargs or {})},
            trainer_kwargs={**self.trainer_kwargs, **(trainer_kwargs or {})},
            **changes,
        )

    def with_trainer(self, trainer: str, **trainer_kwargs) -> Recipe:
        """This recipe's critic and exploration under another trainer and its settings."""
        return dataclasses.replace(self, trainer=trainer, trainer_kwargs=trainer_kwargs)


# What a harness's ``--change NAME=VALUE`` may change in a recipe, and the type of its value:
# the exploration's hold, those of the trainer's settings the recipe itself sets, and the
# reservoir's settings of an echo-state critic (a voting agent's members); a tuple lists a
# setting's words.
RESERVOIR_CHANGEABLE = {
    "spectral_radius": float,
    "input_scale": float,
    "time_constant": float,
    "density": float,
    "input_density": float,
    "distribution": DISTRIBUTIONS,
}
CHANGEABLE = {
    "hold": int,
    "window": int,
    "window_shape": ("sliding", "exponential"),
    "horizon": int,
    "fit_every": int,
    "ridge": float,
    **RESERVOIR_CHANGEABLE,
}


def parse_change(text: str) -> tuple[str, int | float | str]:
    """``"window=40000"`` → ``("window", 40000)``, over :data:`CHANGEABLE`."""
    name, sep, value = text.partition("=")
    if not sep or name not in CHANGEABLE:
        raise ValueError(
            f"--change takes NAME=VALUE with NAME one of {sorted(CHANGEABLE)}, got {text!r}"
        )
    kind = CHANGEABLE[name]
    if isinstance(kind, tuple):
        if value not in kind:
            raise ValueError(f"--change {name}: needs one of {list(kind)}, got {value!r}")
        return name, value
    try:
        number = kind(value)
    except ValueError:
        raise ValueError(
            f"--change {name}: needs an {kind.__name__} value, got {value!r}"
        ) from None
    if number < (0 if kind is float else 1):  # a ridge may be 0, a hold or a window not
        low = "non-negative" if kind is float else "positive"
        raise ValueError(f"--change {name}: needs a {low} value, got {value!r}")
    return name, number


def changed(recipe: Recipe, changes: dict, name: str = "the recipe") -> Recipe:
    """``recipe`` with ``changes`` (:func:`parse_change`'s pairs) applied: ``hold`` to its
    exploration, the reservoir's settings (:data:`RESERVOIR_CHANGEABLE`) to an echo-state
    critic's settings, the others to its trainer's settings — only to settings it already
    has, so that a change cannot silently do nothing."""
    if not changes:
        return recipe
    reservoir = {k: v for k, v in changes.items() if k in RESERVOIR_CHANGEABLE}
    if reservoir and recipe.critic not in RESERVOIR_CRITICS:
        raise ValueError(
            f"{name}: its {recipe.critic!r} critic has no reservoir setting "
            f"{next(iter(reservoir))!r} to change"
        )
    # a voting recipe's per-member values replace one value for all, a per-member leak rate
    # the time constant too (VotingCritic.of_esn_critics, torch_esn.reservoir.coefficient_changes)
    per_member = set(recipe.critic_kwargs.get("member_settings") or ())
    if "leak_rate" in per_member:
        per_member.add("time_constant")
    clash = [k for k in reservoir if k in per_member]
    if clash:
        raise ValueError(
            f"{name}: its members' {clash[0]!r} is set per member (member_settings), so one "
            "value for all would change nothing"
        )
    trainer = {k: v for k, v in changes.items() if k != "hold" and k not in reservoir}
    missing = [k for k in trainer if k not in recipe.trainer_kwargs]
    if missing:
        raise ValueError(
            f"{name}: its {recipe.trainer!r} trainer has no setting {missing[0]!r} to change "
            f"(it sets {sorted(recipe.trainer_kwargs)})"
        )
    hold = {"hold": changes["hold"]} if "hold" in changes else {}
    return recipe.but(critic_kwargs=reservoir, trainer_kwargs=trainer, **hold)


def change_label(name: str, changes: dict) -> str:
    """``"esn-lr+window=40000"``: a recipe's name with its changes."""
    return name + "".join(f"+{k}={v}" for k, v in changes.items())


ESN_LR = Recipe(  # the example's ESN_lr (examples/mountain_car.py)
    critic="esn",
    trainer="finite-horizon",
    observe="position",
    epsilon=ESN_EPSILON,
    hold=5,
    rest_grid=True,
    critic_kwargs=dict(hidden_size=100, episode_start="rest"),
    trainer_kwargs=dict(
        horizon=60, window=50_000, fit_every=1000, ridge=1e-6, standardize=True, fit_random=True
    ),
)
ESN_LR_THESIS = Recipe(  # Algorithm 3 as written, but for held exploration (hold 1: the literal)
    critic="esn",
    trainer="finite-horizon",
    observe="position",
    epsilon=ESN_EPSILON,
    hold=10,
    critic_kwargs=dict(hidden_size=100),
    trainer_kwargs=dict(horizon=20, window=50_000, fit_every=1000, ridge=0.0),
)
NN = dict(trainer="sarsa", epsilon=NN_EPSILON, hold=5, goal_shaping=True)
NN_TRAINER = dict(rate=1.0, gamma=0.95, skip_random=False)
RECIPES = {
    "table": Recipe(
        critic="table",
        trainer="sarsa",
        observe="full",
        epsilon=None,  # greedy on its optimistic Q₀ = 0
        trainer_kwargs=dict(rate=0.5, gamma=1.0),
    ),
    "nn25": Recipe(
        critic="fnn",
        observe="full",
        critic_kwargs=dict(hidden_size=25),
        trainer_kwargs=NN_TRAINER,
        **NN,
    ),
    "nn50": Recipe(
        critic="fnn",
        observe="full",
        critic_kwargs=dict(hidden_size=50),
        trainer_kwargs=NN_TRAINER,
        **NN,
    ),
    "nn-2frame": Recipe(
        critic="fnn",
        observe="position",
        critic_kwargs=dict(hidden_size=25, observation_size=1, frames=2, episode_start="rest"),
        trainer_kwargs=NN_TRAINER,
        **NN,
    ),
    "esn-lr": ESN_LR,
    "esn-td": Recipe(  # the same critic, its readout trained by TD-error gradient (ESN_td)
        critic="esn",
        trainer="sarsa",
        observe="position",
        epsilon=ESN_EPSILON,
        hold=5,
        goal_shaping=True,
        rest_grid=True,
        critic_kwargs=dict(hidden_size=100, episode_start="rest"),
        trainer_kwargs=dict(rate=0.0005, gamma=0.9, skip_random=False),
    ),
    "esn-lr-thesis": ESN_LR_THESIS,
    # the NN₅₀ of ch. 4.5 as written (Fig. 4.8, the outcome-prediction learner): one-step
    # exploration, no goal shaping, random-action steps not trained on; γ is not stated and
    # stays ours
    "nn50-thesis": Recipe(
        critic="fnn",
        trainer="sarsa",
        observe="full",
        epsilon=NN_EPSILON,
        critic_kwargs=dict(hidden_size=50),
        trainer_kwargs=dict(NN_TRAINER, skip_random=True),
    ),
}
# TD learning that works on echo states (experiments.mountain_car_td has the screens): the
# TD fixed point in closed form, and preconditioned TD steps; traces for every TD learner.
PRECONDITIONED = dict(precondition="full", normalize=True, rate=0.3, gamma=0.99, skip_random=False)
LSTD = dict(gamma=1.0, trace_decay=0.9, window=50_000, fit_every=1000, ridge=1e-6, standardize=True)
# the same on an exponential window of 20k rows (λ = 0.95 a refit) instead of the sliding 50k
LSTD_EXP = dict(LSTD, window=20_000, window_shape="exponential")
# the K = 3 mixture gated on a delay embedding of the observation (ch. 7.3)
DELAY_MIXTURE = ESN_LR.but(critic="mixture", critic_kwargs=dict(components=3, gate_input="delay"))
RECIPES.update(
    {
        "esn-lstd": ESN_LR.with_trainer("lstd", **LSTD),
        # the same on an exponential window of 20k rows: the mixture's control (round 19)
        "esn-lstd-exp": ESN_LR.with_trainer("lstd", **LSTD_EXP),
        # the K = 3 echo-gated mixture under LSTD: one coupled system of 3 × 207 unknowns
        # per trial; its 50 blocks of (621²) statistics take 150 MB a trial
        "esn-lstd-mor": ESN_LR.but(critic="mixture", critic_kwargs=dict(components=3)).with_trainer(
            "lstd", **LSTD
        ),
        # the same gated on the delay embedding (x_t, x_{t−1}) of the position
        "esn-lstd-mor-delay": DELAY_MIXTURE.with_trainer("lstd", **LSTD),
        # ... on the exponential window: +0.50 and +0.23 EPT on 30 trials each of tuning seeds
        # 0 and 200 (15k +0.34, 30k −0.03 on seed 0; RESULTS.md, round 19)
        "esn-lstd-mor-delay-exp": DELAY_MIXTURE.with_trainer("lstd", **LSTD_EXP),
        "esn-td-precond": RECIPES["esn-td"].with_trainer("sarsa", **PRECONDITIONED),
        "esn-sarsa-lambda": RECIPES["esn-td"].with_trainer(
            "sarsa", trace_decay=0.9, **PRECONDITIONED
        ),
        "table-sarsa-lambda": RECIPES["table"].with_trainer(
            "sarsa", rate=0.5, gamma=1.0, trace_decay=0.9, traces="replacing"
        ),
        "nn50-sarsa-lambda": RECIPES["nn50"].with_trainer(
            "sarsa", rate=1.0, gamma=0.95, skip_random=False, trace_decay=0.7
        ),
        # ch. 7.3's mixture of readouts as the critic's readout (rl.critics.MixtureCritic):
        # K = 3 components gated on the echo state, or on it and the last Q (the gate
        # refitted every 10 fits), each shrunk towards the trial's global readout. Chosen
        # on 10 trials at seed 0, 31k steps (RESULTS.md, "Mixture-of-readouts critics").
        "esn-lr-mor": ESN_LR.but(critic="mixture", critic_kwargs=dict(components=3, shrinkage=3.0)),
        # the same mixture gated on the delay embedding (x_t, x_{t−1}) of the position, a
        # stand-in for (x, v), or on the echo state by a diagonal Gaussian mixture
        "esn-lr-mor-delay": ESN_LR.but(
            critic="mixture", critic_kwargs=dict(components=3, shrinkage=3.0, gate_input="delay")
        ),
        "esn-lr-mor-delay6": ESN_LR.but(
            critic="mixture", critic_kwargs=dict(components=6, shrinkage=3.0, gate_input="delay")
        ),
        "esn-lr-mor-difference": ESN_LR.but(
            critic="mixture",
            critic_kwargs=dict(components=3, shrinkage=3.0, gate_input="difference"),
        ),
        "esn-lr-mor-gmm": ESN_LR.but(
            critic="mixture",
            critic_kwargs=dict(components=3, shrinkage=3.0, gate="gaussian-mixture"),
        ),
        "esn-lr-mor-q": ESN_LR.but(
            critic="mixture",
            critic_kwargs=dict(
                components=3, gate_input="echo+q", refit_gate_every=10, shrinkage=1.0
            ),
        ),
        # agents of ten ESN_lr critics voting on each action (ch. 4.7's proposal)
        "esn-lr-vote10": ESN_LR.but(critic="esn-vote", critic_kwargs=dict(population=10)),
        # ch. 7.3's echo + Q gate refitted once, at the 21st fit (on a block of greedy
        # rows whose Q the readouts have learnt), after which the window refills for good
        "esn-lr-mor-q1": ESN_LR.but(
            critic="mixture",
            critic_kwargs=dict(
                components=3,
                gate_input="echo+q",
                refit_gate_every=20,
                gate_refits=1,
                shrinkage=3.0,
            ),
        ),
    }
)


@dataclass
class Run:
    """A built learner: the trainer and what :meth:`train` passes to ``trainer.run``."""

    trainer: SarsaTrainer | FiniteHorizonTrainer
    schedule: StagedSchedule
    shaping: dict
    records: torch.Tensor | None = None  # (R, B) goal records, once trained

    def train(self) -> tuple[torch.Tensor, float]:
        """Train the whole schedule: (per-trial final-five EPT (B,), wall seconds). The goal
        records (R, B) stay in ``self.records``."""
        start = time.perf_counter()
        self.records = self.trainer.run(
            self.schedule.total_steps, self.schedule.restarts(), self.shaping
        )
        return final_five(self.records), time.perf_counter() - start


def build(
    recipe: Recipe,
    trials: int,
    repeats: int = 1,
    *,
    seed: int = 0,
    device: str = "cpu",
    writer=None,
) -> Run:
    """The trainer of ``recipe`` for ``trials`` trials on the 31k·``repeats`` schedule."""
    schedule = StagedSchedule(recipe.epsilon or ESN_EPSILON, repeats=repeats)
    env = MountainCar(trials, seed=seed, observe=recipe.observe, device=device)
    critic_kwargs = dict(recipe.critic_kwargs)
    reservoir = recipe.critic in RESERVOIR_CRITICS
    if reservoir:
        critic_kwargs.setdefault("device", device)
        if recipe.rest_grid:  # where episodes start
            critic_kwargs["rest_grid"] = (env.start_low, env.start_high, 171)
    if recipe.critic == "esn-vote":  # member p of agent b seeded (seed + b)·P + p
        P = critic_kwargs.pop("population")
        critic = VotingCritic.of_esn_critics(trials, P, seed=seed, **critic_kwargs)
    else:
        if recipe.critic != "table":
            critic_kwargs.setdefault("seed", seed)
        critic = CRITICS[recipe.critic](trials, **critic_kwargs)
    if not reservoir:
        critic = critic.to(device)
    epsilon = PiecewiseConstant((0.0,), ()) if recipe.epsilon is None else schedule.as_piecewise()
    trainer = TRAINERS[recipe.trainer](
        env,
        critic,
        Exploration(epsilon, hold=recipe.hold),
        seed=seed,
        writer=writer,
        **recipe.trainer_kwargs,
    )
    shaping = {}
    if recipe.goal_shaping:
        shaping["x_goal"] = StagedSchedule(MOUNTAIN_CAR_GOALS, repeats=repeats)
    return Run(trainer, schedule, shaping)


def screen(variants: dict, description: str, heading: str) -> None:
    """The command line of a variant screen: ``variants`` maps a name to (what changes,
    recipe); each chosen variant is trained and printed as a row of a markdown table.
    ``heading`` is formatted with ``trials``, ``steps``, ``seed`` and ``optimum``."""
    import argparse

    from rl.optimal import mountain_car_optimum

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--only", nargs="+", choices=list(variants), default=list(variants))
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    optimum = mountain_car_optimum(300).escapes_per_1000_steps
    steps = StagedSchedule(ESN_EPSILON, repeats=args.repeats).total_steps
    print(heading.format(trials=args.trials, steps=steps, seed=args.seed, optimum=optimum) + "\n")
    print("| variant | change | mean EPT | best | mean/opt | best/opt | time (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.only:
        what, recipe = variants[name]
        ept, seconds = build(recipe, args.trials, args.repeats, seed=args.seed).train()
        mean, std, best = float(ept.mean()), float(ept.std()), float(ept.max())
        print(
            f"| {name} | {what} | {mean:.1f} ± {std:.1f} | {best:.1f} | {mean / optimum:.2f} "
            f"| {best / optimum:.2f} | {seconds:.0f} |",
            flush=True,
        )
