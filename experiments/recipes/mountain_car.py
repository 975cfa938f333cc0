"""Chapter 5's Mountain Car learners (``experiments.mountain_car``): the critics of the
thesis's tables, ESN_lr as the example runs it and as Algorithm 3 writes it, the TD
learners that work on echo states, and the mixture-of-readouts critics of ch. 7.3."""

from __future__ import annotations

from rl.schedules import ESN_EPSILON, NN_EPSILON

from ..recipe import Recipe

ESN_LR = Recipe(
    critic="esn",
    trainer="finite-horizon",
    observe="position",
    description="ESN_lr of examples/mountain_car.py: N 100 at rest, h 60, sliding 50k window, "
    "ridge 1e-6 on standardised features, random-action rows kept, hold 5",
    epsilon=ESN_EPSILON,
    hold=5,
    rest_grid=True,
    critic_kwargs=dict(hidden_size=100, episode_start="rest"),
    trainer_kwargs=dict(
        horizon=60, window=50_000, fit_every=1000, ridge=1e-6, standardize=True, fit_random=True
    ),
)
ESN_LR_THESIS = Recipe(
    critic="esn",
    trainer="finite-horizon",
    observe="position",
    description="Algorithm 3 as written (h 20, plain least squares, random-action rows left "
    "out, echo state from zero), random actions held U{1..10}",
    epsilon=ESN_EPSILON,
    hold=10,
    critic_kwargs=dict(hidden_size=100),
    trainer_kwargs=dict(horizon=20, window=50_000, fit_every=1000, ridge=0.0),
)
NN = dict(trainer="sarsa", epsilon=NN_EPSILON, hold=5, goal_shaping=True)
NN_TRAINER = dict(rate=1.0, gamma=0.95, skip_random=False)
TABLE = Recipe(
    critic="table",
    trainer="sarsa",
    observe="full",
    description="the lookup table of ch. 4 (Algorithm 1), greedy on its optimistic Q₀ = 0",
    epsilon=(0.0,),
    trainer_kwargs=dict(rate=0.5, gamma=1.0),
)
NN50 = Recipe(
    critic="fnn",
    observe="full",
    description="NN₅₀ on the full state (x, ẋ), SARSA, goal shaped",
    critic_kwargs=dict(hidden_size=50),
    trainer_kwargs=NN_TRAINER,
    **NN,
)
ESN_TD = Recipe(
    critic="esn",
    trainer="sarsa",
    observe="position",
    description="ESN_td: ESN_lr's critic, its readout moved by TD-error gradient steps",
    epsilon=ESN_EPSILON,
    hold=5,
    goal_shaping=True,
    rest_grid=True,
    critic_kwargs=dict(hidden_size=100, episode_start="rest"),
    trainer_kwargs=dict(rate=0.0005, gamma=0.9, skip_random=False),
)
# TD learning that works on echo states (experiments.mountain_car_td has the screens): the
# TD fixed point in closed form, and preconditioned TD steps; traces for every TD learner
PRECONDITIONED = dict(precondition="full", normalize=True, rate=0.3, gamma=0.99, skip_random=False)
LSTD = dict(gamma=1.0, trace_decay=0.9, window=50_000, fit_every=1000, ridge=1e-6, standardize=True)
LSTD_EXPONENTIAL = dict(LSTD, window=20_000, window_shape="exponential")
MIXTURE = dict(critic="mixture")


def mixture(description: str, **critic_kwargs) -> Recipe:
    """ESN_lr with a mixture of K readouts (:class:`rl.critics.MixtureCritic`)."""
    return ESN_LR.but(critic_kwargs=critic_kwargs, description=description, **MIXTURE)


DELAY_MIXTURE = mixture("", components=3, gate_input="delay")

RECIPES = {
    "table": TABLE,
    "nn25": NN50.but(
        critic_kwargs=dict(hidden_size=25), description="NN₂₅ on the full state, SARSA"
    ),
    "nn50": NN50,
    "nn-2frame": Recipe(
        critic="fnn",
        observe="position",
        description="NN₂₅ on two frames of the position, SARSA",
        critic_kwargs=dict(hidden_size=25, observation_size=1, frames=2, episode_start="rest"),
        trainer_kwargs=NN_TRAINER,
        **NN,
    ),
    "esn-lr": ESN_LR,
    "esn-td": ESN_TD,
    "esn-lr-thesis": ESN_LR_THESIS,
    "nn50-thesis": NN50.but(
        description="NN₅₀ of ch. 4.5 as written: one-step exploration, no goal shaping, "
        "random-action steps not trained on",
        hold=1,
        goal_shaping=False,
        trainer_kwargs=dict(skip_random=True),
    ),
    "esn-lstd": ESN_LR.with_trainer(
        "lstd", "LSTD-Q(0.9) on ESN_lr's critic, sliding 50k window", **LSTD
    ),
    "esn-lstd-exponential": ESN_LR.with_trainer(
        "lstd", "LSTD-Q(0.9) on ESN_lr's critic, exponential 20k window", **LSTD_EXPONENTIAL
    ),
    "esn-lstd-mor": mixture("", components=3).with_trainer(
        "lstd", "LSTD-Q(0.9), K = 3 readouts gated on the echo state by K-means", **LSTD
    ),
    "esn-lstd-mor-delay": DELAY_MIXTURE.with_trainer(
        "lstd", "LSTD-Q(0.9), K = 3 readouts gated on the delay embedding (x_t, x_t−1)", **LSTD
    ),
    "esn-lstd-mor-delay-exponential": DELAY_MIXTURE.with_trainer(
        "lstd",
        "LSTD-Q(0.9), K = 3 readouts gated on (x_t, x_t−1), exponential 20k window",
        **LSTD_EXPONENTIAL,
    ),
    "esn-td-precond": ESN_TD.with_trainer(
        "sarsa", "ESN_td with preconditioned, normalised TD steps", **PRECONDITIONED
    ),
    "esn-sarsa-lambda": ESN_TD.with_trainer(
        "sarsa", "SARSA(0.9) on ESN_lr's critic, preconditioned", trace_decay=0.9, **PRECONDITIONED
    ),
    "table-sarsa-lambda": TABLE.with_trainer(
        "sarsa",
        "the lookup table with SARSA(0.9) and replacing traces",
        rate=0.5,
        gamma=1.0,
        trace_decay=0.9,
        traces="replacing",
    ),
    "nn50-sarsa-lambda": NN50.with_trainer(
        "sarsa",
        "NN₅₀ with SARSA(0.7)",
        rate=1.0,
        gamma=0.95,
        skip_random=False,
        trace_decay=0.7,
    ),
    "esn-lr-mor": mixture(
        "ESN_lr, K = 3 readouts gated on the echo state, each shrunk towards the global one",
        components=3,
        shrinkage=3.0,
    ),
    "esn-lr-mor-delay": mixture(
        "ESN_lr, K = 3 readouts gated on the delay embedding (x_t, x_t−1), shrunk",
        components=3,
        shrinkage=3.0,
        gate_input="delay",
    ),
    "esn-lr-mor-delay6": mixture(
        "ESN_lr, K = 6 readouts gated on (x_t, x_t−1), shrunk",
        components=6,
        shrinkage=3.0,
        gate_input="delay",
    ),
    "esn-lr-mor-difference": mixture(
        "ESN_lr, K = 3 readouts gated on (x_t, x_t − x_t−1), shrunk",
        components=3,
        shrinkage=3.0,
        gate_input="difference",
    ),
    "esn-lr-mor-gmm": mixture(
        "ESN_lr, K = 3 readouts gated on the echo state by a diagonal Gaussian mixture",
        components=3,
        shrinkage=3.0,
        gate="gaussian-mixture",
    ),
    "esn-lr-mor-q": mixture(
        "ESN_lr, K = 3 readouts gated on the echo state and the last Q (ch. 7.3), gate "
        "refitted every 10 fits",
        components=3,
        gate_input="echo+q",
        refit_gate_every=10,
        shrinkage=1.0,
    ),
    "esn-lr-mor-q-refit-once": mixture(
        "ESN_lr, K = 3 readouts gated on the echo state and the last Q, gate refitted once "
        "at the 21st fit",
        components=3,
        gate_input="echo+q",
        refit_gate_every=20,
        gate_refits=1,
        shrinkage=3.0,
    ),
    "esn-lr-vote10": ESN_LR.but(
        critic="esn-vote",
        critic_kwargs=dict(population=10),
        description="agents of ten ESN_lr critics voting on each action (ch. 4.7)",
    ),
}
