"""TD learning on echo states: ESN_td's diagnosis, SARSA(λ) and LSTD-Q(λ), and the
critic × trainer table on position-only Mountain Car.

    python -m experiments.mountain_car_td --only esn-td esn-td-nlms      # 31k, 30 trials
    python -m experiments.mountain_car_td --table --trials 150 --repeats 5

Every variant is a recipe (``experiments.recipes.mountain_car``) that changes one thing;
rows print final-five EPT as mean ± std and best, as fractions of the value-iteration optimum, and
the wall time.
"""

from __future__ import annotations

from .recipes import RECIPES as ALL_RECIPES
from .screens import screen

RECIPES = ALL_RECIPES["mountain-car"]

ESN_TD = RECIPES["esn-td"]
NLMS = ESN_TD.but(trainer_kwargs=dict(normalize=True, rate=0.1, gamma=0.99))
LSTD = RECIPES["esn-lr"].with_trainer(
    "lstd",
    "LSTD-Q(0.9) on ESN_lr's critic",
    gamma=1.0,
    trace_decay=0.9,
    window=50_000,
    fit_every=1000,
    ridge=1e-6,
    standardize=True,
)

VARIANTS = {  # name: (what changes, recipe)
    "esn-td": (
        "the thesis's ESN_td: rate 0.0005, γ 0.9 (held actions, shaping, rest starts)",
        ESN_TD,
    ),
    "esn-td-gamma-0.99": ("γ = 0.99", ESN_TD.but(trainer_kwargs=dict(gamma=0.99))),
    "esn-td-rate-0.005": ("rate 0.005", ESN_TD.but(trainer_kwargs=dict(rate=0.005))),
    "esn-td-nlms": ("normalised steps α/(1 + ‖z̃‖²), α = 0.1, γ = 0.99", NLMS),
    "esn-td-nlms-0.03": ("normalised, α = 0.03", NLMS.but(trainer_kwargs=dict(rate=0.03))),
    "esn-td-nlms-0.3": ("normalised, α = 0.3", NLMS.but(trainer_kwargs=dict(rate=0.3))),
    "esn-td-nlms-gamma-0.9": ("normalised, γ = 0.9", NLMS.but(trainer_kwargs=dict(gamma=0.9))),
    "esn-td-nlms-no-shaping": ("normalised, no goal shaping", NLMS.but(goal_shaping=False)),
    "esn-td-precond": (
        "preconditioned, normalised steps P∇Q/(1 + ∇QᵀP∇Q), α = 0.3, γ = 0.99",
        ESN_TD.but(trainer_kwargs=dict(precondition="full", normalize=True, rate=0.3, gamma=0.99)),
    ),
    "esn-td-precond-0.1": (
        "α = 0.1",
        ESN_TD.but(trainer_kwargs=dict(precondition="full", normalize=True, rate=0.1, gamma=0.99)),
    ),
    "esn-td-precond-1": (
        "α = 1",
        ESN_TD.but(trainer_kwargs=dict(precondition="full", normalize=True, rate=1.0, gamma=0.99)),
    ),
    "esn-td-precond-raw-0.003": (
        "preconditioned, not normalised, α = 0.003",
        ESN_TD.but(trainer_kwargs=dict(precondition="full", rate=0.003, gamma=0.99)),
    ),
    "esn-td-precond-diagonal": (
        "diagonally preconditioned, normalised, α = 0.3",
        ESN_TD.but(
            trainer_kwargs=dict(precondition="diagonal", normalize=True, rate=0.3, gamma=0.99)
        ),
    ),
    "esn-sarsa-lambda-0.9-precond": (
        "SARSA(λ = 0.9), preconditioned, normalised, α = 0.3",
        ESN_TD.but(
            trainer_kwargs=dict(
                precondition="full", normalize=True, rate=0.3, gamma=0.99, trace_decay=0.9
            )
        ),
    ),
    "esn-sarsa-lambda-0.7-precond": (
        "SARSA(λ = 0.7), preconditioned, normalised, α = 0.3",
        ESN_TD.but(
            trainer_kwargs=dict(
                precondition="full", normalize=True, rate=0.3, gamma=0.99, trace_decay=0.7
            )
        ),
    ),
    "esn-sarsa-lambda-0.5": (
        "SARSA(λ = 0.5), normalised",
        NLMS.but(trainer_kwargs=dict(trace_decay=0.5)),
    ),
    "esn-sarsa-lambda-0.9": (
        "SARSA(λ = 0.9), normalised",
        NLMS.but(trainer_kwargs=dict(trace_decay=0.9)),
    ),
    "esn-sarsa-lambda-0.9-cut": (
        "SARSA(λ = 0.9), traces cut at random actions",
        NLMS.but(trainer_kwargs=dict(trace_decay=0.9, cut_traces_at_random=True)),
    ),
    "esn-lstd-0": ("LSTD-Q(0), γ = 1", LSTD.but(trainer_kwargs=dict(trace_decay=0.0))),
    "esn-lstd-0.5": ("LSTD-Q(0.5)", LSTD.but(trainer_kwargs=dict(trace_decay=0.5))),
    "esn-lstd-0.9": ("LSTD-Q(0.9)", LSTD),
    "esn-lstd-1": (
        "LSTD-Q(1): Monte-Carlo returns",
        LSTD.but(trainer_kwargs=dict(trace_decay=1.0)),
    ),
    "esn-lstd-0.9-gamma-0.99": ("LSTD-Q(0.9), γ = 0.99", LSTD.but(trainer_kwargs=dict(gamma=0.99))),
    "esn-lr": ("ESN_lr (finite-horizon regression), the reference", RECIPES["esn-lr"]),
    "table-sarsa-lambda": (
        "table, SARSA(λ = 0.9), replacing traces, α = 0.2",
        RECIPES["table-sarsa-lambda"],
    ),
    "table-sarsa-lambda-0.5": (
        "table, SARSA(λ = 0.9), replacing, α = 0.5",
        RECIPES["table-sarsa-lambda"].but(trainer_kwargs=dict(rate=0.5)),
    ),
    "table-sarsa-lambda-acc": (
        "table, SARSA(λ = 0.9), accumulating, α = 0.2",
        RECIPES["table-sarsa-lambda"].but(trainer_kwargs=dict(traces="accumulating")),
    ),
    "nn50-sarsa-lambda": ("NN₅₀, SARSA(λ = 0.7), rate 0.5", RECIPES["nn50-sarsa-lambda"]),
    "nn50-sarsa-lambda-0.9": (
        "NN₅₀, SARSA(λ = 0.9), rate 0.5",
        RECIPES["nn50-sarsa-lambda"].but(trainer_kwargs=dict(trace_decay=0.9)),
    ),
    "nn50-sarsa-lambda-1": (
        "NN₅₀, SARSA(λ = 0.7), rate 1",
        RECIPES["nn50-sarsa-lambda"].but(trainer_kwargs=dict(rate=1.0)),
    ),
    "nn50": ("NN₅₀, SARSA (the example's)", RECIPES["nn50"]),
    "table": ("table, SARSA (the example's)", RECIPES["table"]),
}


def main() -> None:
    screen(
        VARIANTS,
        __doc__.splitlines()[0],
        "{trials} trials, {steps} steps, seed {seed}; optimum {optimum:.1f} EPT",
    )


if __name__ == "__main__":
    main()
