"""What each change to the ESN_lr recipe does on position-only Mountain Car.

    python benchmarks/mountain_car_ablation.py                  # 31k schedule, 30 trials
    python benchmarks/mountain_car_ablation.py --repeats 5      # the 155k schedule
    python benchmarks/mountain_car_ablation.py --only thesis ours ours-hold-1

Two recipes and the variants that change one thing in them:

- ``thesis``: Algorithm 3 as the thesis describes it (horizon 20, random-action rows left
  out of the fit, plain least squares), plus random actions held U{1..10} steps, without
  which the goal is essentially never found (SPEC §3);
- ``ours``: the default of ``examples/mountain_car.py`` — random-action rows kept in the
  fit, horizon 60, random actions held U{1..5} steps, ridge 1e-6 on standardised features,
  episodes started from the reservoir's rest state under x₀ (``episode_start="rest"``).

Every variant runs the same trials (seeds ``seed + trial``) and prints final-five EPT as
mean ± std and best, as fractions of the value-iteration optimum, and the wall time.
"""

from __future__ import annotations

import argparse
import time

from rl.critics import ESNCritic
from rl.envs import MountainCar
from rl.metrics import final_five
from rl.optimal import mountain_car_optimum
from rl.schedules import ESN_EPSILON, StagedSchedule
from rl.trainers import Exploration, FiniteHorizonTrainer

THESIS = dict(
    critic=dict(hidden_size=100),
    trainer=dict(horizon=20, window=50_000, fit_every=1000, ridge=0.0),
    hold=10,
)
OURS = dict(
    critic=dict(hidden_size=100, episode_start="rest", rest_grid=(-1.2, 0.5, 171)),
    trainer=dict(
        horizon=60, window=50_000, fit_every=1000, ridge=1e-6, standardize=True, fit_random=True
    ),
    hold=5,
)


def changed(base: dict, **overrides) -> dict:
    config = {key: dict(value) if isinstance(value, dict) else value for key, value in base.items()}
    for key, value in overrides.items():
        if isinstance(value, dict):
            config[key].update(value)
        else:
            config[key] = value
    return config


VARIANTS = {  # name: (what changes, configuration)
    "thesis": ("thesis recipe, random actions held U{1..10}", THESIS),
    "thesis-hold-1": ("per-step random actions (the literal thesis)", changed(THESIS, hold=1)),
    "thesis-fit-random": (
        "random-action rows kept in the fit",
        changed(THESIS, trainer=dict(fit_random=True)),
    ),
    "thesis-horizon-40": ("horizon 40", changed(THESIS, trainer=dict(horizon=40))),
    "thesis-horizon-60": ("horizon 60", changed(THESIS, trainer=dict(horizon=60))),
    "thesis-horizon-10": ("horizon 10", changed(THESIS, trainer=dict(horizon=10))),
    "thesis-std-ridge-1e-4": (
        "ridge 1e-4, standardised",
        changed(THESIS, trainer=dict(ridge=1e-4, standardize=True)),
    ),
    "thesis-radius-0.5": ("spectral radius 0.5", changed(THESIS, critic=dict(spectral_radius=0.5))),
    "thesis-radius-0.99": (
        "spectral radius 0.99",
        changed(THESIS, critic=dict(spectral_radius=0.99)),
    ),
    "thesis-input-0.5": ("input scale 0.5", changed(THESIS, critic=dict(input_scale=0.5))),
    "thesis-window-20k": ("window 20k", changed(THESIS, trainer=dict(window=20_000))),
    "thesis-N-200": ("200 reservoir units", changed(THESIS, critic=dict(hidden_size=200))),
    "thesis-rest-start": (
        "episodes start at the rest state under x₀",
        changed(THESIS, critic=dict(episode_start="rest")),
    ),
    "ours": ("fit-random, horizon 60, hold U{1..5}, standardised ridge 1e-6, rest start", OURS),
    "ours-zero-start": (
        "episodes start at the zero echo state (the thesis)",
        changed(OURS, critic=dict(episode_start="zero")),
    ),
    "ours-hold-1": ("per-step random actions", changed(OURS, hold=1)),
    "ours-hold-10": ("hold U{1..10}", changed(OURS, hold=10)),
    "ours-no-fit-random": (
        "random-action rows left out",
        changed(OURS, trainer=dict(fit_random=False)),
    ),
    "ours-horizon-20": ("horizon 20", changed(OURS, trainer=dict(horizon=20))),
    "ours-horizon-40": ("horizon 40", changed(OURS, trainer=dict(horizon=40))),
    "ours-horizon-100": ("horizon 100", changed(OURS, trainer=dict(horizon=100))),
    "ours-ridge-0": (
        "plain least squares (λ = 0)",
        changed(OURS, trainer=dict(ridge=0.0, standardize=False)),
    ),
    "ours-std-ridge-1e-3": ("ridge 1e-3, standardised", changed(OURS, trainer=dict(ridge=1e-3))),
    "ours-gamma-0.98": ("γ = 0.98", changed(OURS, trainer=dict(gamma=0.98))),
    "ours-leaky": (
        "the thesis's leaky integrator C = 0.44, a = 0.9, Δt = 0.1",
        changed(OURS, critic=dict(time_constant=0.44, leak=0.9, dt=0.1)),
    ),
    "ours-N-200": ("200 reservoir units", changed(OURS, critic=dict(hidden_size=200))),
    "ours-input-0.07": ("input scale 0.07", changed(OURS, critic=dict(input_scale=0.07))),
    "ours-input-0.3": ("input scale 0.3", changed(OURS, critic=dict(input_scale=0.3))),
    "ours-input-0.6": ("input scale 0.6", changed(OURS, critic=dict(input_scale=0.6))),
    "ours-radius-0.6": ("spectral radius 0.6", changed(OURS, critic=dict(spectral_radius=0.6))),
    "ours-radius-0.99": ("spectral radius 0.99", changed(OURS, critic=dict(spectral_radius=0.99))),
    "ours-fit-every-250": ("refit every 250 steps", changed(OURS, trainer=dict(fit_every=250))),
    "ours-window-20k": ("window 20k", changed(OURS, trainer=dict(window=20_000))),
    "ours-no-squares": ("features [u, x] (no squares)", changed(OURS, critic=dict(squares=False))),
    "ours-hold-3": ("hold U{1..3}", changed(OURS, hold=3)),
    "ours-gamma-0.98-horizon-100": (
        "γ = 0.98, horizon 100",
        changed(OURS, trainer=dict(gamma=0.98, horizon=100)),
    ),
}


def run(config: dict, trials: int, repeats: int, seed: int):
    schedule = StagedSchedule(ESN_EPSILON, repeats=repeats)
    env = MountainCar(trials, seed=seed)
    critic = ESNCritic(trials, seed=seed, **config["critic"])
    exploration = Exploration(schedule.as_piecewise(), hold=config["hold"])
    trainer = FiniteHorizonTrainer(env, critic, exploration, seed=seed, **config["trainer"])
    start = time.perf_counter()
    records = trainer.run(schedule.total_steps, schedule.restarts())
    return final_five(records), time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    optimum = mountain_car_optimum(300).escapes_per_1000_steps
    steps = StagedSchedule(ESN_EPSILON, repeats=args.repeats).total_steps
    print(f"ESN_lr, {args.trials} trials, {steps} steps; optimum {optimum:.1f} EPT\n")
    print("| variant | change | mean EPT | best | mean/opt | best/opt | time (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.only:
        what, config = VARIANTS[name]
        ept, seconds = run(config, args.trials, args.repeats, args.seed)
        mean, std, best = float(ept.mean()), float(ept.std()), float(ept.max())
        print(
            f"| {name} | {what} | {mean:.1f} ± {std:.1f} | {best:.1f} | {mean / optimum:.2f} "
            f"| {best / optimum:.2f} | {seconds:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
