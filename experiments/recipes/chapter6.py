"""Chapter 6's learners (``experiments.chapter6``): the Modified Mountain Car and Acrobot,
seen through positions and angles only.

``esn-lr`` is each problem's ESN_lr as the results page scores it; a name's suffixes say
how a recipe differs from it (``-sliding20k``: a sliding window of 20k steps instead of
the exponential one of 15k rows; ``-hold5``: random actions held U{1..5}; ``-vote10``:
agents of ten such critics voting; ``-n100``: reservoirs of N = 100; ``-thesis``: the
recipe as chapter 6 describes it).
"""

from __future__ import annotations

import torch

from ..recipe import Recipe
from .mountain_car import PRECONDITIONED

# The thesis's leaky-integrator reservoir (ch. 5.1.3: C = 0.44, a = 0.9) at each problem's Δt.
LEAKY = {"modified-mountain-car": 0.05, "acrobot": 0.2}


def thesis_esn_lr(problem: str, hidden_size: int, horizon: int, description: str) -> Recipe:
    """ESN_lr as chapter 6 describes it: the chapter-5 reservoir (leaky, C = 0.44, a = 0.9,
    Δt of the problem), features [u, x, u², x²], per-step random actions, random-action rows
    left out, plain least squares, refit every 1000 steps on a sliding 20k window."""
    return Recipe(
        critic="esn",
        trainer="finite-horizon",
        observe="position",
        description=description,
        hold=1,
        critic_kwargs=dict(
            hidden_size=hidden_size, time_constant=0.44, decay=0.9, dt=LEAKY[problem]
        ),
        trainer_kwargs=dict(
            horizon=horizon, window=20_000, window_shape="sliding", fit_every=1000, ridge=0.0
        ),
    )


def thesis_reservoir(problem: str, hidden_size: int, horizon: int, description: str) -> Recipe:
    """The chapter-5 improvements on the thesis's reservoir: random actions held U{1..5}
    steps, the echo state started at rest under the first observation (tabulated where the
    problem has one start position), random-action rows kept, ridge 1e-6 on standardised
    features."""
    return thesis_esn_lr(problem, hidden_size, horizon, description).but(
        hold=5,
        rest_grid=problem == "modified-mountain-car",
        critic_kwargs=dict(episode_start="rest"),
        trainer_kwargs=dict(ridge=1e-6, standardize=True, fit_random=True),
    )


PACKED = dict(statistics="packed", row_dtype=torch.float32)
# every refit weighs the older statistics by λ = 1 − 1000 / 15000, the weights summing to
# 15k rows
EXPONENTIAL_15K = dict(window=15_000, window_shape="exponential")
SELECT = dict(select_readouts=True)
SELECT_BACKOFF = dict(select_readouts="backoff")


def nn_sarsa(observe: str, observation_size: int, description: str) -> Recipe:
    """NN₅₀ with SARSA (rate 1, γ 0.99, held exploration): two frames of the positions
    (``observe="position"``, starting at rest) or the full state."""
    frames = dict(frames=2, episode_start="rest") if observe == "position" else {}
    return Recipe(
        critic="fnn",
        trainer="sarsa",
        observe=observe,
        description=description,
        hold=5,
        critic_kwargs=dict(hidden_size=50, observation_size=observation_size, **frames),
        trainer_kwargs=dict(rate=1.0, gamma=0.99, skip_random=False),
    )


def vote(recipe: Recipe, population: int, description: str, **critic_kwargs) -> Recipe:
    """Agents of ``population`` critics of ``recipe`` voting (``critic_kwargs`` of
    :meth:`rl.critics.VotingCritic.of_esn_critics`: members' settings, rule, electors)."""
    return recipe.but(
        critic="esn-vote",
        description=description,
        critic_kwargs=dict(population=population, **critic_kwargs),
    )


def described(recipe: Recipe, description: str, **changes) -> Recipe:
    return recipe.but(description=description, **changes)


# The Modified Mountain Car: N = 200 (406 features), h = 150.
MMCP_THESIS_RESERVOIR = thesis_reservoir(
    "modified-mountain-car",
    200,
    150,
    "ESN_lr on the thesis's reservoir (α 0.9, σ_in 0.14, C 0.44), sliding 20k window, hold 5",
)
MMCP_SLIDING_20K = MMCP_THESIS_RESERVOIR.but(
    description="ESN_lr's reservoir on a sliding 20k window, hold 5",
    critic_kwargs=dict(spectral_radius=0.4, input_scale=0.07, time_constant=0.125),
)
MMCP_HOLD5 = MMCP_SLIDING_20K.but(
    description="ESN_lr with random actions held U{1..5}", trainer_kwargs=EXPONENTIAL_15K
)
MMCP_ESN_LR = MMCP_HOLD5.but(
    hold=10,
    description="ESN_lr: N 200 at rest, α 0.4, σ_in 0.07, C 0.125, h 150, exponential 15k "
    "window, ridge 1e-6 standardised, hold U{1..10}",
)

# Acrobot: N = 400 (808 features), h = 200; an exponential window (or, for a sliding one,
# float32-packed blocks) and float32 rows keep 150 trials in memory.
ACROBOT_THESIS_RESERVOIR = thesis_reservoir(
    "acrobot",
    400,
    200,
    "ESN_lr on the thesis's reservoir (α 0.9, σ_in 0.14, C 0.44), sliding 20k window",
).but(trainer_kwargs=PACKED)
ACROBOT_SLIDING_20K = ACROBOT_THESIS_RESERVOIR.but(
    description="ESN_lr's reservoir on a sliding 20k window",
    critic_kwargs=dict(spectral_radius=0.5, input_scale=0.07),
)
ACROBOT_SLIDING_40K = ACROBOT_SLIDING_20K.but(
    description="ESN_lr's reservoir on a sliding 40k window", trainer_kwargs=dict(window=40_000)
)
ACROBOT_ESN_LR = ACROBOT_SLIDING_20K.but(
    description="ESN_lr: N 400 at rest, α 0.5, σ_in 0.07, C 0.44, h 200, exponential 15k "
    "window, ridge 1e-6 standardised, hold U{1..5}",
    trainer_kwargs=EXPONENTIAL_15K,
)
ACROBOT_MIXED_RADII = (0.4, 0.5, 0.6, 0.7, 0.8) * 2

MODIFIED_MOUNTAIN_CAR = {
    "esn-lr": MMCP_ESN_LR,
    "esn-lr-thesis-reservoir-sliding20k-hold5": MMCP_THESIS_RESERVOIR,
    "esn-lr-r0.5-c0.2-sliding20k-hold5": MMCP_THESIS_RESERVOIR.but(
        description="ESN_lr on α 0.5, σ_in 0.14, C 0.2, sliding 20k window, hold 5",
        critic_kwargs=dict(spectral_radius=0.5, time_constant=0.2),
    ),
    "esn-lr-sliding20k-hold5": MMCP_SLIDING_20K,
    "esn-lr-sliding40k-hold5": MMCP_SLIDING_20K.but(
        description="ESN_lr's reservoir on a sliding 40k window, hold 5",
        trainer_kwargs=dict(window=40_000),
    ),
    "esn-lr-hold5": MMCP_HOLD5,
    "esn-lr-select": described(
        MMCP_ESN_LR,
        "ESN_lr keeping a refit only if its first greedy episode is no longer",
        trainer_kwargs=SELECT,
    ),
    "esn-lr-select-backoff": described(
        MMCP_ESN_LR,
        "ESN_lr with readout selection that backs off after rejections",
        trainer_kwargs=SELECT_BACKOFF,
    ),
    "esn-lr-thesis": thesis_esn_lr(
        "modified-mountain-car", 200, 150, "ESN_lr as chapter 6 describes it (N 200, h 150)"
    ),
    "esn-lr-vote5": vote(MMCP_ESN_LR, 5, "agents of 5 ESN_lr critics voting"),
    "esn-lr-vote10": vote(MMCP_ESN_LR, 10, "agents of 10 ESN_lr critics voting"),
    "esn-lr-vote10-n100": vote(
        MMCP_ESN_LR, 10, "agents of 10 ESN_lr critics of N = 100 voting", hidden_size=100
    ),
    "esn-lr-vote10-n100-hold5": vote(
        MMCP_HOLD5, 10, "agents of 10 critics of N = 100 voting, hold 5", hidden_size=100
    ),
    "esn-lr-vote10-n100-sliding20k-hold5": vote(
        MMCP_SLIDING_20K,
        10,
        "agents of 10 critics of N = 100 voting, sliding 20k window, hold 5",
        hidden_size=100,
    ),
    "esn-lr-vote10-n100-sliding40k-hold5": vote(
        MMCP_SLIDING_20K.but(trainer_kwargs=dict(window=40_000)),
        10,
        "agents of 10 critics of N = 100 voting, sliding 40k window, hold 5",
        hidden_size=100,
    ),
    "esn-lr-vote20-n100": vote(
        MMCP_ESN_LR, 20, "agents of 20 ESN_lr critics of N = 100 voting", hidden_size=100
    ),
    "esn-lr-vote10-n100-mean": vote(
        MMCP_ESN_LR,
        10,
        "agents of 10 critics of N = 100 acting on their members' mean Q",
        hidden_size=100,
        rule="mean",
    ),
    "esn-lr-vote10-n100-fit1": vote(
        MMCP_ESN_LR,
        10,
        "agents of 10 critics of N = 100 acting on the member that fits the returns best",
        hidden_size=100,
        rule="fit",
        electors=1,
    ),
    "esn-lr-vote10-n100-fit5": vote(
        MMCP_ESN_LR,
        10,
        "agents of 10 critics of N = 100, the 5 that fit the returns best voting",
        hidden_size=100,
        rule="fit",
        electors=5,
    ),
    "esn-lstd": MMCP_ESN_LR.with_trainer(
        "lstd",
        "LSTD-Q(0.9) on ESN_lr's critic, sliding 20k window",
        gamma=1.0,
        trace_decay=0.9,
        window=20_000,
        ridge=1e-6,
        standardize=True,
    ),
    "esn-sarsa-lambda": MMCP_ESN_LR.with_trainer(
        "sarsa", "SARSA(0.9) on ESN_lr's critic, preconditioned", trace_decay=0.9, **PRECONDITIONED
    ),
    "nn-2frame": nn_sarsa("position", 1, "NN₅₀ on two frames of the position, SARSA"),
    "nn-full": nn_sarsa("full", 2, "NN₅₀ on the full state (x, ẋ), SARSA"),
}

ACROBOT = {
    "esn-lr": ACROBOT_ESN_LR,
    "esn-lr-sliding40k": ACROBOT_SLIDING_40K,
    "esn-lr-select": described(
        ACROBOT_ESN_LR,
        "ESN_lr keeping a refit only if its first greedy episode is no longer",
        trainer_kwargs=SELECT,
    ),
    "esn-lr-select-backoff": described(
        ACROBOT_ESN_LR,
        "ESN_lr with readout selection that backs off after rejections",
        trainer_kwargs=SELECT_BACKOFF,
    ),
    "esn-lr-thesis-reservoir-sliding20k": ACROBOT_THESIS_RESERVOIR,
    "esn-lr-r0.6-sliding20k": ACROBOT_THESIS_RESERVOIR.but(
        description="ESN_lr on α 0.6, σ_in 0.14, sliding 20k window",
        critic_kwargs=dict(spectral_radius=0.6),
    ),
    "esn-lr-sliding20k": ACROBOT_SLIDING_20K,
    "esn-lr-n800-sliding20k": ACROBOT_SLIDING_20K.but(
        description="ESN_lr's reservoir at N = 800 on a sliding 20k window",
        critic_kwargs=dict(hidden_size=800),
    ),
    "esn-lr-h300-sliding20k": ACROBOT_SLIDING_20K.but(
        description="ESN_lr's reservoir with returns over h = 300, sliding 20k window",
        trainer_kwargs=dict(horizon=300),
    ),
    "esn-lr-thesis": thesis_esn_lr(
        "acrobot", 400, 200, "ESN_lr as chapter 6 describes it (N 400, h 200)"
    ).but(trainer_kwargs=PACKED),
    "esn-lr-f32": described(
        ACROBOT_ESN_LR,
        "ESN_lr with each block's products in float32 on centred rows",
        trainer_kwargs=dict(product_dtype=torch.float32),
    ),
    "esn-lr-vote10": vote(ACROBOT_ESN_LR, 10, "agents of 10 ESN_lr critics voting"),
    "esn-lr-vote10-n200": vote(
        ACROBOT_ESN_LR, 10, "agents of 10 ESN_lr critics of N = 200 voting", hidden_size=200
    ),
    "esn-lr-vote10-n100-sliding40k-hold2": vote(
        ACROBOT_SLIDING_40K.but(hold=2),
        10,
        "agents of 10 critics of N = 100 voting, sliding 40k window, hold 2",
        hidden_size=100,
    ),
    "esn-lr-vote10-n100-sliding20k": vote(
        ACROBOT_SLIDING_20K,
        10,
        "agents of 10 critics of N = 100 voting, sliding 20k window",
        hidden_size=100,
    ),
    "esn-lr-vote20-n100": vote(
        ACROBOT_ESN_LR, 20, "agents of 20 ESN_lr critics of N = 100 voting", hidden_size=100
    ),
    "esn-lr-vote10-n100-r0.7-sliding20k": vote(
        ACROBOT_SLIDING_20K,
        10,
        "agents of 10 critics of N = 100 at α 0.7 voting, sliding 20k window",
        hidden_size=100,
        spectral_radius=0.7,
    ),
    "esn-lr-vote10-n100-mixed-radii-sliding20k": vote(
        ACROBOT_SLIDING_20K,
        10,
        "agents of 10 critics of N = 100, two at each α of 0.4 … 0.8, sliding 20k window",
        hidden_size=100,
        member_settings=dict(spectral_radius=ACROBOT_MIXED_RADII),
    ),
    "nn-2frame": nn_sarsa("position", 2, "NN₅₀ on two frames of the angles, SARSA"),
    "nn-full": nn_sarsa("full", 4, "NN₅₀ on the full state, SARSA"),
    "cmac": Recipe(
        critic="tiles",
        trainer="sarsa",
        observe="full",
        description="Sutton (1996): full state, 48 tilings, SARSA(0.9) with replacing traces, "
        "α 0.2, greedy on the optimistic Q₀ = 0",
        epsilon=(0.0,),
        trainer_kwargs=dict(rate=0.2, gamma=1.0, trace_decay=0.9, traces="replacing"),
    ),
}
