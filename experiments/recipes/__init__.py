"""Every harness's recipes, by problem: ``RECIPES[problem][name]`` is a
:class:`~experiments.recipe.Recipe` with a one-line ``description`` (``--list`` prints
them). Mountain Car's are chapter 5's (:mod:`.mountain_car`), the Modified Mountain Car's
and Acrobot's chapter 6's (:mod:`.chapter6`), CartPole's without velocities
:mod:`.cartpole`'s."""

from __future__ import annotations

from .cartpole import RECIPES as CARTPOLE
from .chapter6 import ACROBOT, MODIFIED_MOUNTAIN_CAR
from .mountain_car import RECIPES as MOUNTAIN_CAR

RECIPES = {
    "mountain-car": MOUNTAIN_CAR,
    "modified-mountain-car": MODIFIED_MOUNTAIN_CAR,
    "acrobot": ACROBOT,
    "cartpole-novel": CARTPOLE,
}


def recipe_list(problem: str) -> str:
    """One line per recipe of ``problem``: its name and what it is."""
    recipes = RECIPES[problem]
    width = max(map(len, recipes))
    return "\n".join(f"{name:<{width}}  {r.description}" for name, r in recipes.items())


__all__ = ["RECIPES", "recipe_list"]
