r"""Attractor analysis of a learned policy (thesis ch. 4.4–4.5): closed-loop fixed points
of the Mountain Car at rest, their stability classes, and their mobility during training.

A greedy policy π(x, ẋ) closes the loop ẍ = f(x, ẋ, π(x, ẋ)). Its fixed points are where
the car can rest: ẋ = 0 and ẍ = 0. On a grid x₀ < x₁ < … < x_{G−1} the analysis evaluates

.. math:: f_g = f(x_g, 0, \pi(x_g, 0)),

puts a fixed point in cell [x_g, x_{g+1}) wherever f changes sign there (or f_g = 0), at the
linear interpolate x* = x_g − f_g (x_{g+1} − x_g) / (f_{g+1} − f_g), and classifies it by
the signs of the acceleration after perturbing the velocity by ∓ε (eq. 4.4):

.. math:: \operatorname{sign}\bigl(f(x^*, -\varepsilon, \pi), f(x^*, +\varepsilon, \pi)\bigr) =
    \begin{cases} (+, -) & \text{stable} \\ (-, +) & \text{unstable} \\
    \text{equal signs} & \text{semi-stable.} \end{cases}

A sign change the policy makes by switching action between neighbouring points is a fixed
point too: the thesis's saddle at x ≈ 0.4 (two opposing semi-stable points) is one. The
thesis uses a 0.1 grid of x on [−1.2, 0.5] and ε = Δẋ = 0.1 (ch. 4.4); so do the defaults.
A mobility event is a change of a cell's class (appearance, disappearance or change of
stability) between successive records (ch. 4.5); the records over training are the
bifurcation diagram (Fig. 4.6, 4.8).

Everything is batched over the B trials of a critic: results are dense (B, G − 1) tensors
over the grid's cells, with class code 0 where a cell holds no fixed point. Critics with a
full-state ``q_at(states)`` (``TableCritic``, single-frame ``FNNCritic``) have a greedy
policy here; a position-only ``ESNCritic`` is analysed by the probe of ch. 5.2.1
(:func:`probe_fixed_points`). Ties go to the lowest action index (the trainers break ties
at random, so a tied state has no single greedy action).

Beyond fixed points: trial-outcome prediction from the records (ch. 4.6:
:func:`natural_break`, :func:`embed`, :func:`predict_outcomes`) and echo-state maps
(ch. 5.4: :func:`greedy_rollout`, :func:`echo_state_map`).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

NONE, STABLE, UNSTABLE, SEMI_STABLE = 0, 1, 2, 3
CLASS_NAMES = {NONE: "none", STABLE: "stable", UNSTABLE: "unstable", SEMI_STABLE: "semi-stable"}

# the thesis's grid (ch. 4.4): x ∈ [−1.2, 0.5] in steps of 0.1
THESIS_GRID = (-1.2, 0.5, 18)

Policy = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class FixedPoints:
    """Fixed points of B closed loops on one grid.

    Attributes:
        grid: (G,) positions x_g.
        location: (B, G − 1) x* of the fixed point in each cell, NaN where there is none.
        kind: (B, G − 1) int8 class code (``NONE``, ``STABLE``, ``UNSTABLE``, ``SEMI_STABLE``).
    """

    grid: torch.Tensor
    location: torch.Tensor
    kind: torch.Tensor

    def count(self) -> torch.Tensor:
        """Fixed points per trial, (B,)."""
        return (self.kind != NONE).sum(-1)

    def points(self, trial: int) -> list[tuple[float, str]]:
        """Trial ``trial``'s fixed points as (x*, class name), left to right."""
        kind, location = self.kind[trial], self.location[trial]
        cells = torch.nonzero(kind != NONE).flatten().tolist()
        return [(float(location[c]), CLASS_NAMES[int(kind[c])]) for c in cells]


@dataclass
class FixedPointRecords:
    """Fixed points recorded every ``every`` training steps: the bifurcation diagram.

    Attributes:
        steps: (R,) training steps at which each record was taken.
        location, kind: (R, B, G − 1), as in :class:`FixedPoints`.
        goals: (steps // log_every, B) the trainer's goal records over the same run.
    """

    grid: torch.Tensor
    steps: torch.Tensor
    location: torch.Tensor
    kind: torch.Tensor
    goals: torch.Tensor

    def mobility(self) -> torch.Tensor:
        """Mobility events between successive records per trial, (R − 1, B)."""
        return mobility_events(self.kind)


def check_grid(grid) -> torch.Tensor:
    """A (G,) float64 grid, strictly increasing with G ≥ 2, from a tensor or (low, high, G)."""
    if isinstance(grid, tuple) and len(grid) == 3 and not isinstance(grid[0], torch.Tensor):
        low, high, points = grid
        if isinstance(points, bool) or not isinstance(points, int) or points < 2:
            raise ValueError(f"grid's number of points must be an integer ≥ 2, got {points!r}")
        if not float(low) < float(high):
            raise ValueError(f"grid's low must be below its high, got ({low}, {high})")
        return torch.linspace(float(low), float(high), points, dtype=torch.float64)
    grid = torch.as_tensor(grid, dtype=torch.float64)
    if grid.dim() != 1 or len(grid) < 2:
        raise ValueError(f"grid must be 1-D with at least 2 points, got shape {tuple(grid.shape)}")
    if not bool(torch.isfinite(grid).all()) or not bool((grid.diff() > 0).all()):
        raise ValueError("grid must be finite and strictly increasing")
    return grid


def greedy_policy(critic) -> Policy:
    """The critic's greedy action index at full states (B, G, 2) → (B, G) int64; ties go to
    the lowest index. Needs a critic with ``q_at`` (table, single-frame FNN)."""
    if not hasattr(critic, "q_at"):
        raise TypeError(
            f"{type(critic).__name__} has no full-state q_at(states): the fixed-point "
            "analysis needs a full-state critic (TableCritic, FNNCritic with frames=1)"
        )
    return lambda states: critic.q_at(states).argmax(-1)


def classify(before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """Eq. 4.4's class from the accelerations after −ε and +ε velocity perturbations."""
    sb, sa = torch.sign(before), torch.sign(after)
    kind = torch.full(before.shape, SEMI_STABLE, dtype=torch.int8, device=before.device)
    kind[(sb > 0) & (sa < 0)] = STABLE
    kind[(sb < 0) & (sa > 0)] = UNSTABLE
    return kind


def sign_changes(x: torch.Tensor, f: torch.Tensor):
    """Where f (B, G) on the grid x (B, G) changes sign in cell [x_g, x_{g+1}) (or is 0 at
    x_g): ``(crossing, location, at)``, (B, G − 1) each — the mask, the linear interpolate
    x* = x_g − f_g (x_{g+1} − x_g) / (f_{g+1} − f_g) (NaN where none), and x* with the
    cell's left edge where there is none (a finite point to evaluate anything at)."""
    left, right = f[:, :-1], f[:, 1:]
    crossing = (left == 0) | (left * right < 0)
    slope = torch.where(left * right < 0, right - left, torch.ones_like(left))
    at = torch.where(crossing, x[:, :-1] - left * x.diff(dim=-1) / slope, x[:, :-1])
    location = torch.where(crossing, at, torch.full_like(at, float("nan")))
    return crossing, location, at


def fixed_points(
    env, policy: Policy, grid=THESIS_GRID, *, perturbation: float = 0.1
) -> FixedPoints:
    """Closed-loop fixed points of ``policy`` on ``env``'s car dynamics (module docstring).

    Args:
        env: a car environment (``MountainCar``, ``ModifiedMountainCar``) whose
            ``acceleration(x, v, a)`` and ``action_values`` define f; its B is the batch.
        policy: action indices at states, (B, G, 2) → (B, G) (e.g. :func:`greedy_policy`).
        grid: (G,) positions or (low, high, G); default the thesis's 0.1 grid.
        perturbation: ε, the velocity perturbation of eq. 4.4.
    """
    if isinstance(perturbation, bool) or not float(perturbation) > 0:
        raise ValueError(f"perturbation must be a positive number, got {perturbation!r}")
    acceleration = closed_loop_acceleration(env, policy)
    grid = check_grid(grid)
    B = env.num_envs
    x = grid.to(device=env.device).expand(B, -1).contiguous()
    f = acceleration(x, torch.zeros_like(x))  # (B, G)
    crossing, location, at = sign_changes(x, f)
    eps = torch.full_like(at, float(perturbation))
    kind = classify(acceleration(at, -eps), acceleration(at, eps))
    kind = torch.where(crossing, kind, torch.zeros_like(kind))
    return FixedPoints(grid=grid, location=location, kind=kind)


def closed_loop_acceleration(env, policy: Policy) -> Callable:
    """ẍ = f(x, ẋ, π(x, ẋ)) of a car environment under ``policy``: a function of positions
    and velocities (B, G) → (B, G)."""
    if not hasattr(env, "acceleration") or not hasattr(env, "action_values"):
        raise TypeError(
            f"env must have acceleration(x, v, a) and action_values (a car environment), "
            f"got {type(env).__name__}"
        )
    forces = torch.as_tensor(env.action_values, dtype=torch.float64)

    def acceleration(x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        actions = policy(torch.stack([x, v], -1))
        if actions.shape != x.shape:
            raise ValueError(
                f"policy must return action indices of shape {tuple(x.shape)}, got "
                f"{tuple(actions.shape)}"
            )
        a = forces.to(actions.device)[actions.long()].to(x)
        return env.acceleration(x, v, a)

    return acceleration


def rest_acceleration(env, policy: Policy, grid=THESIS_GRID) -> torch.Tensor:
    """ẍ at rest, f(x_g, 0, π(x_g, 0)), on the grid (B, G): the curve whose sign changes
    are :func:`fixed_points` (Fig. 4.5)."""
    grid = check_grid(grid)
    x = grid.to(device=env.device).expand(env.num_envs, -1).contiguous()
    return closed_loop_acceleration(env, policy)(x, torch.zeros_like(x))


@torch.no_grad()
def phase_portrait(env, policy: Policy, starts: torch.Tensor, steps: int = 400) -> torch.Tensor:
    """Closed-loop paths of each trial's ``policy`` from S start states (Fig. 4.7, 4.9):
    (steps + 1, B, S, 2) states (x, ẋ) under ``env``'s dynamics, NaN after a path reaches
    the goal (the environment's own test). ``starts``: (S, 2). The environment itself is
    not stepped."""
    needs = ("_advance", "_terminated", "action_values", "x_goal")
    if not all(hasattr(env, name) for name in needs):
        raise TypeError(f"env must be a Mountain Car environment, got {type(env).__name__}")
    starts = torch.as_tensor(starts, dtype=torch.float64)
    if starts.dim() != 2 or starts.shape[-1] != 2:
        raise ValueError(f"starts must be (S, 2) states (x, ẋ), got {tuple(starts.shape)}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    forces = torch.as_tensor(env.action_values, dtype=torch.float64, device=env.device)
    state = starts.to(env.device).expand(env.num_envs, -1, -1).clone()  # (B, S, 2)
    done = torch.zeros(state.shape[:2], dtype=torch.bool, device=env.device)
    paths = [state.clone()]
    for _ in range(steps):
        actions = policy(state)
        if actions.shape != state.shape[:2]:
            raise ValueError(
                f"policy must return action indices of shape {tuple(state.shape[:2])}, got "
                f"{tuple(actions.shape)}"
            )
        state = torch.where(done.unsqueeze(-1), state, env._advance(state, forces[actions.long()]))
        paths.append(torch.where(done.unsqueeze(-1), float("nan"), state))
        # the environment's own goal test (Gymnasium's dynamics also need ẋ ≥ 0)
        done |= env._terminated(state.reshape(-1, 2)).view(done.shape)
    return torch.stack(paths)


@torch.no_grad()
def probe_fixed_points(env, critic, grid=THESIS_GRID) -> FixedPoints:
    """Fixed points of a position-only ESN critic's closed loop by the probe of ch. 5.2.1,
    for all B trials at once.

    A critic that sees x only has no Q at (x, ẋ ± ε): its action depends on its echo state.
    So, at each grid point x_g: the echo state starts an episode there (the critic's own
    ``reset``), the greedy action is taken from (x_g, 0), and the velocity v₁ of that first
    iterate stands for the acceleration; fixed points are its sign changes, interpolated
    as in :func:`fixed_points`. Stability: from a fixed point x*, the strongest negative
    and positive actions are pushed for one step (the stand-ins for ∓Δẋ), the critic then
    acts greedily for a second step, and the signs of the velocity change between the two
    iterates are classified by eq. 4.4. The critic's echo state is restored afterwards; the
    environment is not stepped (its dynamics are evaluated apart from its state).
    """
    for name in ("h", "reset", "q_values", "commit"):
        if not hasattr(critic, name):
            raise TypeError(f"{type(critic).__name__} lacks {name}: the probe needs an ESN critic")
    if not hasattr(env, "_advance") or not hasattr(env, "action_values"):
        raise TypeError(f"env must be a car environment, got {type(env).__name__}")
    grid = check_grid(grid).to(device=critic.h.device, dtype=critic.h.dtype)
    saved, saved_features = critic.h.clone(), critic._features
    forces = torch.as_tensor(env.action_values, dtype=critic.h.dtype, device=critic.h.device)
    B = critic.h.shape[0]

    def start(x):  # (B,) positions: an episode starts there, at rest
        critic.reset(None, x.unsqueeze(-1))
        return torch.stack([x, torch.zeros_like(x)], -1)

    def act(state, action=None):  # one iterate from ``state``; greedy unless ``action``
        q = critic.q_values(state[:, :1])
        action = q.argmax(-1) if action is None else action
        critic.commit(action)
        return env._advance(state, forces[action])

    try:
        f = torch.stack([act(start(grid[g].expand(B)))[:, 1] for g in range(len(grid))], -1)
        x = grid.expand(B, -1)
        crossing, location, at = sign_changes(x, f)
        pushes = (int(forces.argmin()), int(forces.argmax()))  # −Δẋ, +Δẋ
        change = []
        for push in pushes:
            per_cell = []
            for c in range(at.shape[1]):
                first = act(start(at[:, c]), torch.full((B,), push, device=at.device))
                second = act(first)
                per_cell.append(second[:, 1] - first[:, 1])
            change.append(torch.stack(per_cell, -1))
        kind = classify(*change)
        kind = torch.where(crossing, kind, torch.zeros_like(kind))
    finally:
        critic.h.copy_(saved)
        critic._features = saved_features
    return FixedPoints(grid=grid.to(torch.float64), location=location.double(), kind=kind)


def mobility_events(kind: torch.Tensor) -> torch.Tensor:
    """Cells whose class changed between successive records, per trial: (R, B, G − 1) class
    codes → (R − 1, B) counts."""
    if not isinstance(kind, torch.Tensor) or kind.dim() != 3 or len(kind) < 2:
        got = tuple(kind.shape) if isinstance(kind, torch.Tensor) else type(kind).__name__
        raise ValueError(f"kind must have shape (R ≥ 2, B, cells), got {got}")
    return (kind[1:] != kind[:-1]).sum(-1)


def record_fixed_points(
    trainer,
    steps: int,
    *,
    every: int = 1000,
    grid=THESIS_GRID,
    perturbation: float = 0.1,
    restarts: Sequence[int] = (),
    shaping=None,
) -> FixedPointRecords:
    """Train ``trainer`` to ``steps`` steps, recording the fixed points of its critic's
    greedy policy before training and every ``every`` steps (ch. 4.5: every 1000 steps):
    by :func:`fixed_points` for a full-state critic (one with ``q_at``), by
    :func:`probe_fixed_points` for an ESN critic.

    The run is the same as ``trainer.run(steps, restarts, shaping)``: training goes on in
    chunks, and the analysis reads the critic without changing it or any random stream.
    """
    if isinstance(every, bool) or not isinstance(every, int) or every <= 0:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    grid = check_grid(grid)
    if hasattr(trainer.critic, "q_at"):  # a full-state critic: eq. 4.4 directly
        policy = greedy_policy(trainer.critic)
        analyse = functools.partial(
            fixed_points, trainer.env, policy, grid, perturbation=perturbation
        )
    else:  # a position-only ESN: the probe of ch. 5.2.1
        analyse = functools.partial(probe_fixed_points, trainer.env, trainer.critic, grid)
    records, marks = [analyse()], [trainer.step_count]
    while trainer.step_count < steps:
        trainer.run(min(trainer.step_count + every, steps), restarts, shaping)
        records.append(analyse())
        marks.append(trainer.step_count)
    return FixedPointRecords(
        grid=grid,
        steps=torch.tensor(marks),
        location=torch.stack([r.location for r in records]).cpu(),
        kind=torch.stack([r.kind for r in records]).cpu(),
        goals=trainer.recorder.records,
    )


# --------------------------------------------------------------- outcome prediction (ch. 4.6)
def natural_break(scores: torch.Tensor) -> float:
    """The threshold splitting 1-D scores into two groups with the least within-group
    variance (two-class Jenks / Otsu: exact over all splits of the sorted scores). Ch. 4.6
    divides successful from unsuccessful trials at such a break (1500 goals there)."""
    x = torch.as_tensor(scores, dtype=torch.float64).flatten().sort().values
    if len(x) < 2 or float(x[0]) == float(x[-1]):
        raise ValueError("scores must hold at least two distinct values")
    n = len(x)
    k = torch.arange(1, n, dtype=torch.float64)  # left group sizes
    left_sum, left_sq = x.cumsum(0)[:-1], (x * x).cumsum(0)[:-1]
    right_sum, right_sq = x.sum() - left_sum, (x * x).sum() - left_sq
    within = left_sq - left_sum**2 / k + right_sq - right_sum**2 / (n - k)
    within[x[1:] == x[:-1]] = float("inf")  # a split must fall between distinct values
    i = int(within.argmin())
    return float((x[i] + x[i + 1]) / 2)


def embed(kind: torch.Tensor, records: int, cells: torch.Tensor | None = None) -> torch.Tensor:
    """Fixed-point structure embedded in time (ch. 4.6): per trial, the class of every cell
    (one-hot over stable, unstable, semi-stable) in each of the first ``records`` records,
    concatenated. ``cells`` keeps only those cells (default: the cells that ever hold a fixed
    point in any trial, the thesis's reduced space). (R, B, G − 1) → (B, records·|cells|·3)."""
    if not 1 <= records <= len(kind):
        raise ValueError(f"records must be in [1, {len(kind)}], got {records}")
    if cells is None:
        cells = torch.nonzero((kind != NONE).any(0).any(0)).flatten()
    window = kind[:records][:, :, cells].long()  # (L, B, K)
    onehot = torch.nn.functional.one_hot(window, 4)[..., 1:].double()  # drop "none"
    return onehot.permute(1, 0, 2, 3).reshape(kind.shape[1], -1)


@dataclass
class OutcomePrediction:
    """Per embedding length: K-means (k = 2) true-positive rates of each class (ch. 4.6,
    Fig. 4.11) and a cross-validated logistic regression's balanced accuracy."""

    steps: list[int]
    kmeans_success: list[float]
    kmeans_failure: list[float]
    logistic_balanced: list[float]

    def earliest(self, accuracy: float = 0.9) -> int | None:
        """The first embedding length (steps) at which the classifier's balanced accuracy
        reaches ``accuracy``."""
        for step, value in zip(self.steps, self.logistic_balanced, strict=True):
            if value >= accuracy:
                return step
        return None


def predict_outcomes(
    records: FixedPointRecords,
    success: torch.Tensor,
    lengths: Sequence[int],
    *,
    folds: int = 5,
    seed: int = 0,
) -> OutcomePrediction:
    """Can a trial's success be told from its early attractor? For each embedding length L
    (records), cluster the embeddings (:func:`embed`) with K-means, k = 2, name the two
    clusters one to one by the classes (the naming with the higher mean rate), and give
    each class's true-positive rate
    (the thesis's measure); and fit a logistic regression (scikit-learn), scored by
    stratified ``folds``-fold cross-validated balanced accuracy.

    Args:
        records: fixed-point records of B trials. success: (B,) bool outcome per trial.
        lengths: embedding lengths in records (the record at step 0 is the first).
    """
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_score

    success = torch.as_tensor(success, dtype=torch.bool)
    if success.shape != (records.kind.shape[1],):
        raise ValueError(
            f"success must have shape ({records.kind.shape[1]},), got {tuple(success.shape)}"
        )
    y = success.numpy()
    if y.all() or not y.any():
        raise ValueError("success must hold both successful and unsuccessful trials")
    steps, tp_success, tp_failure, balanced = [], [], [], []
    cells = torch.nonzero((records.kind != NONE).any(0).any(0)).flatten()
    for length in lengths:
        x = embed(records.kind, length, cells).numpy()
        with warnings.catch_warnings():  # early embeddings may all be equal: one cluster
            warnings.simplefilter("ignore", ConvergenceWarning)
            labels = KMeans(2, n_init=10, random_state=seed).fit_predict(x).astype(bool)
        # name the clusters one to one, the way that gives the higher mean of the two rates
        rates = [((c == y)[y].mean(), (c == y)[~y].mean()) for c in (labels, ~labels)]
        rate_success, rate_failure = max(rates, key=sum)
        tp_success.append(float(rate_success))
        tp_failure.append(float(rate_failure))
        splits = StratifiedKFold(folds, shuffle=True, random_state=seed)
        model = LogisticRegression(max_iter=2000, C=1.0)
        balanced.append(
            float(cross_val_score(model, x, y, cv=splits, scoring="balanced_accuracy").mean())
        )
        steps.append(int(records.steps[length - 1]))
    return OutcomePrediction(steps, tp_success, tp_failure, balanced)


@dataclass
class OutcomeComponents:
    """Principal components of the time-embedded fixed-point records (ch. 4.6, Fig. 4.12),
    each reshaped to (records, cells, 3): the weight of every (record, cell, class).

    Attributes:
        unsuccessful, successful: the first component of each class's trials alone.
        overall: (C, records, cells, 3) the first C components of all trials.
        explained: (C,) the share of variance each overall component explains.
        steps: (records,) training steps; positions: (cells,) the cells' midpoints.
    """

    unsuccessful: torch.Tensor
    successful: torch.Tensor
    overall: torch.Tensor
    explained: torch.Tensor
    steps: torch.Tensor
    positions: torch.Tensor


def outcome_components(
    records: FixedPointRecords, success: torch.Tensor, length: int, components: int = 4
) -> OutcomeComponents:
    """PCA (scikit-learn) of :func:`embed` over the first ``length`` records, as the thesis
    does it: on the unsuccessful trials, on the successful ones, and on all. The sign of a
    component is arbitrary; each is returned with its largest weight positive."""
    from sklearn.decomposition import PCA

    success = torch.as_tensor(success, dtype=torch.bool)
    if success.shape != (records.kind.shape[1],):
        raise ValueError(
            f"success must have shape ({records.kind.shape[1]},), got {tuple(success.shape)}"
        )
    cells = torch.nonzero((records.kind != NONE).any(0).any(0)).flatten()
    x = embed(records.kind.cpu(), length, cells.cpu()).numpy()
    y = success.cpu().numpy()
    for name, rows in (("unsuccessful", ~y), ("successful", y)):
        if rows.sum() < 2:
            raise ValueError(f"need at least two {name} trials, got {int(rows.sum())}")

    def fitted(data, count):
        pca = PCA(count).fit(data)
        weights = torch.from_numpy(pca.components_)
        largest = weights.gather(1, weights.abs().argmax(1, keepdim=True))
        return weights * largest.sign(), torch.from_numpy(pca.explained_variance_ratio_)

    shape = (length, len(cells), 3)
    overall, explained = fitted(x, min(components, *x.shape))
    return OutcomeComponents(
        unsuccessful=fitted(x[~y], 1)[0][0].view(shape),
        successful=fitted(x[y], 1)[0][0].view(shape),
        overall=overall.view(-1, *shape),
        explained=explained,
        steps=records.steps[:length].clone(),
        positions=((records.grid[:-1] + records.grid[1:]) / 2)[cells],
    )


# ------------------------------------------------------------ echo-state maps (ch. 5.4, Fig. 5.6)
@dataclass
class GreedyRollout:
    """What a critic saw and did on greedy steps: echo states (T, B, N), the environment's
    full states (T, B, S) at the same steps, the actions (T, B) and their Q values (T, B)
    (None where not recorded)."""

    echo_states: torch.Tensor
    states: torch.Tensor
    actions: torch.Tensor
    values: torch.Tensor | None = None


def greedy_steps(critic, env, obs: torch.Tensor, steps: int, echo: bool = False):
    """Greedy steps (ties to the lowest index) from ``obs``, restarting finished episodes
    (environment and critic); yields per step the action (B,), its Q (B,), the full state
    it was taken in (B, S), the echo state after the choice (B, N) if ``echo`` (else None),
    whether the step reached the goal (B,) and whether the episode ended (B,). At each
    yield, the finished trials' ``env.full_state`` is already their next start."""
    for _ in range(steps):
        values = critic.q_values(obs)
        action = values.argmax(-1)
        q = values.gather(-1, action.unsqueeze(-1))[:, 0]
        critic.commit(action)
        state = env.full_state.clone()
        h = critic.h.clone() if echo else None
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated | truncated
        if bool(done.any()):
            obs = env.reset(done)
            critic.reset(done, obs)
        yield action, q, state, h, terminated, done


@torch.no_grad()
def greedy_rollout(critic, env, steps: int) -> GreedyRollout:
    """Run ``critic``'s greedy policy (ε = 0, ties to the lowest index) on ``env`` for
    ``steps`` steps from the current state, resetting finished episodes, and record the
    echo state after each choice (the critic's ``h``) beside the true state it was formed in.
    The rollout moves the critic and the environment on: run it after training."""
    if not hasattr(critic, "h"):
        raise TypeError(f"{type(critic).__name__} has no echo state h (an ESNCritic has)")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    echo, states, actions, values = [], [], [], []
    steps = greedy_steps(critic, env, env.observation, steps, echo=True)
    for action, q, state, h, _, _ in steps:
        states.append(state)
        echo.append(h)
        actions.append(action)
        values.append(q)
    return GreedyRollout(*(torch.stack(v) for v in (echo, states, actions, values)))


def explained_by_clusters(values: torch.Tensor, labels: torch.Tensor, clusters: int):
    """Per trial, the fraction of the variance of ``values`` (T, B) that the cluster means
    explain (1 − within-cluster / total sum of squares), for labels (T, B) in [0, K)."""
    values = values.double()
    onehot = torch.nn.functional.one_hot(labels.long(), clusters).double()  # (T, B, K)
    counts = onehot.sum(0)  # (B, K)
    means = (onehot * values.unsqueeze(-1)).sum(0) / counts.clamp(min=1)
    fitted = (onehot * means).sum(-1)  # (T, B)
    within = ((values - fitted) ** 2).sum(0)
    total = ((values - values.mean(0)) ** 2).sum(0)
    return 1 - within / total.clamp(min=torch.finfo(torch.float64).tiny)


@dataclass
class EchoStateMap:
    """K-means clusters of each trial's echo states (Fig. 5.6) and what they encode.

    Attributes:
        labels: (T, B) cluster of each visited echo state.
        explained: (B, S) fraction of each true state variable's variance (x, ẋ for the
            car) that the clusters explain: the echo states encode a variable the
            observation lacks when its fraction is high.
    """

    labels: torch.Tensor
    explained: torch.Tensor


def echo_state_map(rollout: GreedyRollout, clusters: int = 20, *, seed: int = 0) -> EchoStateMap:
    """Cluster every trial's echo states with K-means (``torch_esn.KMeansGate``, K = 20 as
    in ch. 5.4, all trials as one batched fit) and measure what the clusters encode."""
    from torch_esn import KMeansGate

    _, B, N = rollout.echo_states.shape
    gate = KMeansGate(
        clusters,
        N,
        instances=B,
        n_init=3,
        seed=seed,
        dtype=rollout.echo_states.dtype,
        device=rollout.echo_states.device,
    )
    gate.fit(rollout.echo_states.transpose(0, 1))
    labels = gate.predict(rollout.echo_states.transpose(0, 1)).mT  # (T, B)
    explained = torch.stack(
        [
            explained_by_clusters(rollout.states[..., s], labels, clusters)
            for s in range(rollout.states.shape[-1])
        ],
        -1,
    )
    return EchoStateMap(labels, explained)


# ----------------------------------------------------------- policy trees (ch. 6, Fig. 6.4, 6.7)
@dataclass
class PolicyTree:
    """The prefix tree of B action sequences from one start state.

    Attributes:
        depth, parent, action, count: per node (the root, depth 0, is node 0 with parent −1
            and action −1): its step, its parent node, the action that leads to it, and how
            many sequences pass through it.
        leaves: (B,) the node at which each sequence ends.
    """

    depth: torch.Tensor
    parent: torch.Tensor
    action: torch.Tensor
    count: torch.Tensor
    leaves: torch.Tensor

    def branching(self) -> torch.Tensor:
        """Distinct prefixes at each depth, (max depth + 1,): where the policies part."""
        return torch.bincount(self.depth)


def _check_sequences(actions, lengths) -> tuple[torch.Tensor, torch.Tensor]:
    """B action sequences (T, B) and their lengths (B,), all T by default; on the CPU."""
    if not isinstance(actions, torch.Tensor) or actions.dim() != 2:
        raise ValueError("actions must be a (T, B) tensor of action indices")
    T, B = actions.shape
    lengths = torch.full((B,), T) if lengths is None else torch.as_tensor(lengths).long().cpu()
    if lengths.shape != (B,) or bool((lengths < 0).any()) or bool((lengths > T).any()):
        raise ValueError(f"lengths must be (B,) = ({B},) values in [0, {T}]")
    return actions.long().cpu(), lengths


def policy_tree(actions: torch.Tensor, lengths: torch.Tensor | None = None) -> PolicyTree:
    """Build the tree of B action sequences (T, B) (sequence b uses its first
    ``lengths[b]`` actions; all T by default), one depth at a time over all sequences."""
    actions, lengths = _check_sequences(actions, lengths)
    T, B = actions.shape
    C = int(actions.max()) + 1 if actions.numel() else 1
    depth, parent, action, count = [0], [-1], [-1], [B]
    node = torch.zeros(B, dtype=torch.long)  # each sequence's current node
    for t in range(T):
        alive = lengths > t
        if not bool(alive.any()):
            break
        key = node[alive] * C + actions[t, alive]
        keys, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
        first = len(depth)
        depth += [t + 1] * len(keys)
        parent += (keys // C).tolist()
        action += (keys % C).tolist()
        count += counts.tolist()
        node[alive] = first + inverse
    return PolicyTree(
        torch.tensor(depth), torch.tensor(parent), torch.tensor(action), torch.tensor(count), node
    )


def action_runs(actions: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
    """How many maximal runs of one repeated action each of B sequences (T, B) is made of,
    over its first ``lengths[b]`` actions (all T by default), (B,); 0 for an empty one.

    A bang-bang swing-up is about a run per half swing: the shortest Acrobot swing-up the
    beam search finds on the default integrator (63 steps) is ten runs, ``++++------…``,
    and a policy that takes one half swing more needs eleven."""
    actions, lengths = _check_sequences(actions, lengths)
    T = actions.shape[0]
    inside = torch.arange(1, T)[:, None] < lengths  # (T − 1, B): step t + 1 is in the sequence
    changes = ((actions[1:] != actions[:-1]) & inside).sum(0)
    return torch.where(lengths > 0, changes + 1, 0)


@dataclass
class Episodes:
    """One greedy episode per trial: actions (T, B), the full states they were taken in
    (T, B, S), and each episode's length (B,) (T where it did not end)."""

    actions: torch.Tensor
    states: torch.Tensor
    lengths: torch.Tensor


@torch.no_grad()
def greedy_episodes(critic, env, max_steps: int) -> Episodes:
    """Each trial's greedy episode from a fresh start (``env.reset()``), all trials at
    once, until its goal (or time-out) or ``max_steps``. The critic and the environment are
    moved on: run it after training."""
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps <= 0:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    obs = env.reset()
    critic.reset(None, obs)
    lengths = torch.full((obs.shape[0],), max_steps, device=obs.device)
    running = torch.ones(obs.shape[0], dtype=torch.bool, device=obs.device)
    actions, states = [], []
    for t, (action, _, state, _, _, done) in enumerate(greedy_steps(critic, env, obs, max_steps)):
        actions.append(action)
        states.append(state)
        lengths[done & running] = t + 1
        running &= ~done
        if not bool(running.any()):
            break
    return Episodes(torch.stack(actions).cpu(), torch.stack(states).cpu(), lengths.cpu())
