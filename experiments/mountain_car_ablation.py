"""What each change to the ESN_lr recipe does on position-only Mountain Car.

    python -m experiments.mountain_car_ablation                 # 31k schedule, 30 trials
    python -m experiments.mountain_car_ablation --repeats 5     # the 155k schedule
    python -m experiments.mountain_car_ablation --only thesis ours ours-hold-1

Two recipes (``experiments.recipes.mountain_car``) and the variants that change one thing in them:

- ``thesis``: Algorithm 3 as the thesis describes it (horizon 20, random-action rows left
  out of the fit, plain least squares), plus random actions held U{1..10} steps, without
  which the goal is essentially never found;
- ``ours``: the example's ESN_lr — random-action rows kept in the fit, horizon 60, random
  actions held U{1..5} steps, ridge 1e-6 on standardised features, episodes started from the
  reservoir's rest state under x₀.

Every variant runs the same trials (seeds ``seed + trial``) and prints final-five EPT as
mean ± std and best, as fractions of the value-iteration optimum, and the wall time.
"""

from __future__ import annotations

from .recipes.mountain_car import ESN_LR as OURS
from .recipes.mountain_car import ESN_LR_THESIS as THESIS
from .screens import screen

VARIANTS = {  # name: (what changes, recipe)
    "thesis": ("thesis recipe, random actions held U{1..10}", THESIS),
    "thesis-hold-1": ("per-step random actions (the literal thesis)", THESIS.but(hold=1)),
    "thesis-fit-random": (
        "random-action rows kept in the fit",
        THESIS.but(trainer_kwargs=dict(fit_random=True)),
    ),
    "thesis-horizon-10": ("horizon 10", THESIS.but(trainer_kwargs=dict(horizon=10))),
    "thesis-horizon-40": ("horizon 40", THESIS.but(trainer_kwargs=dict(horizon=40))),
    "thesis-horizon-60": ("horizon 60", THESIS.but(trainer_kwargs=dict(horizon=60))),
    "thesis-std-ridge-1e-4": (
        "ridge 1e-4, standardised",
        THESIS.but(trainer_kwargs=dict(ridge=1e-4, standardize=True)),
    ),
    "thesis-radius-0.5": (
        "spectral radius 0.5",
        THESIS.but(critic_kwargs=dict(spectral_radius=0.5)),
    ),
    "thesis-radius-0.99": (
        "spectral radius 0.99",
        THESIS.but(critic_kwargs=dict(spectral_radius=0.99)),
    ),
    "thesis-input-0.5": ("input scale 0.5", THESIS.but(critic_kwargs=dict(input_scale=0.5))),
    "thesis-window-20k": ("window 20k", THESIS.but(trainer_kwargs=dict(window=20_000))),
    "thesis-N-200": ("200 reservoir units", THESIS.but(critic_kwargs=dict(hidden_size=200))),
    "thesis-rest-start": (
        "episodes start at the rest state under x₀",
        THESIS.but(critic_kwargs=dict(episode_start="rest")),
    ),
    "ours": ("fit-random, horizon 60, hold U{1..5}, standardised ridge 1e-6, rest start", OURS),
    "ours-zero-start": (
        "episodes start at the zero echo state (the thesis)",
        OURS.but(critic_kwargs=dict(episode_start="zero"), rest_grid=False),
    ),
    "ours-hold-1": ("per-step random actions", OURS.but(hold=1)),
    "ours-hold-3": ("hold U{1..3}", OURS.but(hold=3)),
    "ours-hold-10": ("hold U{1..10}", OURS.but(hold=10)),
    "ours-no-fit-random": (
        "random-action rows left out",
        OURS.but(trainer_kwargs=dict(fit_random=False)),
    ),
    "ours-horizon-20": ("horizon 20", OURS.but(trainer_kwargs=dict(horizon=20))),
    "ours-horizon-40": ("horizon 40", OURS.but(trainer_kwargs=dict(horizon=40))),
    "ours-horizon-100": ("horizon 100", OURS.but(trainer_kwargs=dict(horizon=100))),
    "ours-ridge-0": (
        "plain least squares (λ = 0)",
        OURS.but(trainer_kwargs=dict(ridge=0.0, standardize=False)),
    ),
    "ours-std-ridge-1e-3": ("ridge 1e-3, standardised", OURS.but(trainer_kwargs=dict(ridge=1e-3))),
    "ours-gamma-0.98": ("γ = 0.98", OURS.but(trainer_kwargs=dict(gamma=0.98))),
    "ours-gamma-0.98-horizon-100": (
        "γ = 0.98, horizon 100",
        OURS.but(trainer_kwargs=dict(gamma=0.98, horizon=100)),
    ),
    "ours-leaky": (
        "the thesis's leaky integrator C = 0.44, a = 0.9, Δt = 0.1",
        OURS.but(critic_kwargs=dict(time_constant=0.44, decay=0.9, dt=0.1)),
    ),
    "ours-N-200": ("200 reservoir units", OURS.but(critic_kwargs=dict(hidden_size=200))),
    "ours-input-0.07": ("input scale 0.07", OURS.but(critic_kwargs=dict(input_scale=0.07))),
    "ours-input-0.3": ("input scale 0.3", OURS.but(critic_kwargs=dict(input_scale=0.3))),
    "ours-input-0.6": ("input scale 0.6", OURS.but(critic_kwargs=dict(input_scale=0.6))),
    "ours-radius-0.6": ("spectral radius 0.6", OURS.but(critic_kwargs=dict(spectral_radius=0.6))),
    "ours-radius-0.99": (
        "spectral radius 0.99",
        OURS.but(critic_kwargs=dict(spectral_radius=0.99)),
    ),
    "ours-fit-every-250": ("refit every 250 steps", OURS.but(trainer_kwargs=dict(fit_every=250))),
    "ours-window-20k": ("window 20k", OURS.but(trainer_kwargs=dict(window=20_000))),
    "ours-no-squares": (
        "features [u, x] (no squares)",
        OURS.but(critic_kwargs=dict(squares=False)),
    ),
}


def main() -> None:
    screen(
        VARIANTS,
        __doc__.splitlines()[0],
        "ESN_lr, {trials} trials, {steps} steps; optimum {optimum:.1f} EPT",
    )


if __name__ == "__main__":
    main()
