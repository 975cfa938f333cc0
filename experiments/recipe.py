"""A learner as data: which critic and trainer, what it observes, how it explores, and the
one syntax in which a command line changes it (``--change NAME=VALUE[,NAME=VALUE…]``).

Every harness (``experiments.mountain_car``, ``experiments.chapter6``, the screens) holds
its learners as :class:`Recipe` s and builds them with :func:`experiments.problems.build`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from torch_esn.coefficients import COEFFICIENTS, coefficient_changes
from torch_esn.weights import DISTRIBUTIONS

# the critics built on an echo state network: "esn" (rl.critics.ESNCritic), "mixture"
# (rl.critics.MixtureCritic) and "esn-vote" (agents of rl.critics.ESNCritic members voting)
RESERVOIR_CRITICS = ("esn", "mixture", "esn-vote")
CRITICS = ("table", "fnn", "tiles", *RESERVOIR_CRITICS)
TRAINERS = ("sarsa", "finite-horizon", "lstd")


@dataclass(frozen=True)
class Recipe:
    """One learner: which critic and trainer, what it observes, how it explores.

    Attributes:
        critic: ``"table"``, ``"fnn"``, ``"tiles"``, ``"esn"``, ``"mixture"`` or
            ``"esn-vote"`` (agents of ``population`` ESN critics voting,
            :class:`~rl.critics.VotingCritic`); critic_kwargs: its settings.
        trainer: ``"sarsa"``, ``"finite-horizon"`` or ``"lstd"``; trainer_kwargs: its
            settings.
        observe: ``"full"`` or ``"position"`` (the positions or angles only).
        description: one line saying what the recipe is (``--list`` prints it).
        epsilon: None for the problem's ε schedule; else the recipe's own ε, one value for
            the whole run (``(0.0,)``: greedy throughout) or one per stage of a staged
            problem (Mountain Car's seven stages).
        hold: random actions held U{1..hold} steps.
        goal_shaping: None for the problem's own choice (chapter 6 always shapes its goal,
            Mountain Car does not); True or False to say.
        rest_grid: tabulate the ESN's rest states over the problem's start positions
            (one-dimensional observations; :class:`~rl.critics.RestStateTable`).
    """

    critic: str
    trainer: str
    observe: str
    description: str
    epsilon: tuple[float, ...] | None = None
    hold: int = 1
    goal_shaping: bool | None = None
    rest_grid: bool = False
    critic_kwargs: dict = field(default_factory=dict)
    trainer_kwargs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.critic not in CRITICS:
            raise ValueError(f"critic must be one of {list(CRITICS)}, got {self.critic!r}")
        if self.trainer not in TRAINERS:
            raise ValueError(f"trainer must be one of {list(TRAINERS)}, got {self.trainer!r}")
        if self.observe not in ("full", "position"):
            raise ValueError(f"observe must be 'full' or 'position', got {self.observe!r}")
        if self.rest_grid and self.critic not in RESERVOIR_CRITICS:
            raise ValueError(f"rest_grid needs an echo-state critic, got {self.critic!r}")

    def but(self, critic_kwargs=None, trainer_kwargs=None, **changes) -> Recipe:
        """This recipe with some settings changed (the kwargs dicts are merged)."""
        return dataclasses.replace(
            self,
            critic_kwargs={**self.critic_kwargs, **(critic_kwargs or {})},
            trainer_kwargs={**self.trainer_kwargs, **(trainer_kwargs or {})},
            **changes,
        )

    def with_trainer(self, trainer: str, description: str, **trainer_kwargs) -> Recipe:
        """This recipe's critic and exploration under another trainer and its settings."""
        return dataclasses.replace(
            self, trainer=trainer, description=description, trainer_kwargs=trainer_kwargs
        )


# What ``--change NAME=VALUE`` may change in a recipe, and the type of its value: the
# exploration's hold, those of the trainer's settings the recipe itself sets, and the
# reservoir's settings of an echo-state critic (a voting agent's members); a tuple lists a
# setting's words.
RESERVOIR_CHANGEABLE = {
    "spectral_radius": float,
    "input_scale": float,
    "leak_rate": float,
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


def parse_change(text: str, allowed=CHANGEABLE) -> dict[str, int | float | str]:
    """``"window=40000,ridge=1e-6"`` → ``{"window": 40000, "ridge": 1e-6}``, each name
    among ``allowed`` (default :data:`CHANGEABLE`) and each value of its type."""
    changes: dict[str, int | float | str] = {}
    for item in text.split(","):
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or name not in allowed:
            raise ValueError(
                f"--change takes NAME=VALUE[,NAME=VALUE…] with NAME one of {sorted(allowed)}, "
                f"got {text!r}"
            )
        kind = allowed[name]
        if isinstance(kind, tuple):
            if value not in kind:
                raise ValueError(f"--change {name}: needs one of {list(kind)}, got {value!r}")
            changes[name] = value
            continue
        try:
            number = kind(value)
        except ValueError:
            raise ValueError(
                f"--change {name}: needs an {kind.__name__} value, got {value!r}"
            ) from None
        if number < (0 if kind is float else 1):  # a ridge may be 0, a hold or a window not
            low = "non-negative" if kind is float else "positive"
            raise ValueError(f"--change {name}: needs a {low} value, got {value!r}")
        changes[name] = number
    return changes


def parse_changes(texts) -> dict[str, int | float | str]:
    """Every ``--change`` of a command line, merged in order (a later value wins)."""
    merged: dict[str, int | float | str] = {}
    for text in texts:
        merged.update(parse_change(text))
    return merged


# the reservoir coefficients a screen varies per instance (torch_esn.Reservoir)
SCREENED = {name: float for name in COEFFICIENTS}


def parse_variant(text: str) -> dict[str, float]:
    """A screen's variant, ``"spectral_radius=0.6,leak_rate=0.5"``: the syntax of
    :func:`parse_change` over the reservoir coefficients of :data:`SCREENED`."""
    return parse_change(text, SCREENED)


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
    # the time constant too (VotingCritic.of_esn_critics, coefficient_changes)
    per_member = set(recipe.critic_kwargs.get("member_settings") or ())
    if "leak_rate" in per_member:
        per_member.add("time_constant")
    clash = [k for k in reservoir if k in per_member]
    if clash:
        raise ValueError(
            f"{name}: its members' {clash[0]!r} is set per member (member_settings), so one "
            "value for all would change nothing"
        )
    coefficients = {k: v for k, v in reservoir.items() if k in COEFFICIENTS}
    reservoir = {**reservoir, **coefficient_changes(coefficients)}
    trainer = {k: v for k, v in changes.items() if k != "hold" and k not in RESERVOIR_CHANGEABLE}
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


def describe(changes: dict) -> str:
    """``"spectral_radius 0.6, leak_rate 0.5"``."""
    return ", ".join(
        f"{name} {value:.4g}" if isinstance(value, float) else f"{name} {value}"
        for name, value in changes.items()
    )
