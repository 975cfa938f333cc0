"""ESN_lr on CartPole-v1 without velocities (``experiments.cartpole``)."""

from __future__ import annotations

from ..recipe import Recipe

ESN_LR = Recipe(
    critic="esn",
    trainer="finite-horizon",
    observe="position",
    description="ESN_lr on (x, θ) scaled by their limits: N 200 at rest, input scale 1, two "
    "one-hot actions, h 100 of the native +1 rewards, sliding 20k window, ridge 1e-6 "
    "standardised",
    critic_kwargs=dict(hidden_size=200, actions=2, input_scale=1.0, episode_start="rest"),
    trainer_kwargs=dict(
        horizon=100,
        gamma=1.0,
        window=20_000,
        fit_every=1000,
        ridge=1e-6,
        standardize=True,
        fit_random=True,
    ),
)

RECIPES = {"esn-lr": ESN_LR}
