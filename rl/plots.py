"""Figures of analysis results (matplotlib, the ``plot`` extra: imported only when a figure
is drawn). Each function takes results, not models, and returns a ``Figure``."""

from __future__ import annotations

from pathlib import Path

import torch

from .analysis import (
    CLASS_NAMES,
    NONE,
    SEMI_STABLE,
    STABLE,
    UNSTABLE,
    FixedPointRecords,
    FixedPoints,
    OutcomeComponents,
    OutcomePrediction,
)

STYLE = {
    STABLE: dict(marker="o", color="tab:blue"),
    UNSTABLE: dict(marker="x", color="tab:red"),
    SEMI_STABLE: dict(marker="^", color="tab:green"),
}


def _pyplot():
    try:
        import matplotlib
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("figures need matplotlib: pip install 'torch-esn[plot]'") from error
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bifurcation_diagram(
    records: FixedPointRecords, trial: int = 0, reference=None, goals: bool = True
):
    """Fixed points of one trial against training steps, marked by class (Fig. 4.6, 4.8),
    over its goals per 1000 steps; ``reference`` (x*, class name) pairs (e.g. the optimal
    policy's) are drawn as lines."""
    if not 0 <= trial < records.kind.shape[1]:
        raise ValueError(f"trial must be in [0, {records.kind.shape[1]}), got {trial}")
    plt = _pyplot()
    rows = 2 if goals else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.6 * rows + 1), sharex=True, squeeze=False)
    ax = axes[0, 0]
    kind, location = records.kind[:, trial], records.location[:, trial]
    steps = records.steps.double()[:, None].expand_as(location)
    for code, style in STYLE.items():
        mask = kind == code
        if bool(mask.any()):
            ax.scatter(steps[mask], location[mask], s=9, label=CLASS_NAMES[code], **style)
    for x, name in reference or ():
        code = next(c for c, n in CLASS_NAMES.items() if n == name and c != NONE)
        ax.axhline(x, color=STYLE[code]["color"], ls="--", lw=0.8)
    ax.set_ylabel("fixed point x* (ẋ = 0)")
    ax.set_ylim(float(records.grid[0]), float(records.grid[-1]))
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"trial {trial}: closed-loop fixed points during training")
    if goals:
        per_block = records.goals[:, trial].double()
        block = int(records.steps[-1]) / max(len(per_block), 1)
        axes[1, 0].plot((torch.arange(len(per_block)) + 1) * block, per_block, lw=0.8)
        axes[1, 0].set_ylabel(f"goals per {block:.0f} steps")
    axes[-1, 0].set_xlabel("training step")
    fig.tight_layout()
    return fig


def echo_state_clusters(rollout, echo_map, trial: int = 0, names=("x", "ẋ")):
    """The true states a trial visited, coloured by the K-means cluster of the echo state
    formed there (Fig. 5.6): clusters that separate along ẋ show the reservoir holding the
    velocity its input lacks."""
    B = rollout.states.shape[1]
    if not 0 <= trial < B:
        raise ValueError(f"trial must be in [0, {B}), got {trial}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    states = rollout.states[:, trial]
    ax.scatter(
        states[:, 0], states[:, 1], c=echo_map.labels[:, trial], cmap="tab20", s=4, alpha=0.8
    )
    share = ", ".join(
        f"{n} {float(f):.2f}" for n, f in zip(names, echo_map.explained[trial], strict=False)
    )
    ax.set_title(f"trial {trial}: echo-state clusters (variance explained: {share})", fontsize=9)
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    fig.tight_layout()
    return fig


ACTION_COLOURS = ("tab:red", "tab:gray", "tab:blue", "tab:green", "tab:purple")


def policy_tree_figure(actions: torch.Tensor, lengths: torch.Tensor, action_names=None):
    """Greedy action sequences from one start state as a tree (Fig. 6.4, 6.7): a node per
    distinct prefix at each step, edges coloured by the action and as thick as the number
    of trials that take them; trials are stacked in the lexicographic order of their
    sequences, so trials that act alike share branches."""
    from .analysis import policy_tree

    tree = policy_tree(actions, lengths)
    B = actions.shape[1]
    sequences = [tuple(actions[: int(lengths[b]), b].tolist()) for b in range(B)]
    rank = torch.empty(B, dtype=torch.float64)
    rank[torch.tensor(sorted(range(B), key=lambda b: sequences[b]))] = torch.arange(
        B, dtype=torch.float64
    )
    total = torch.zeros(len(tree.depth), dtype=torch.float64).index_add_(0, tree.leaves, rank)
    for depth in range(int(tree.depth.max()), 0, -1):  # children's rank sums to parents
        nodes = torch.nonzero(tree.depth == depth).flatten()
        total.index_add_(0, tree.parent[nodes], total[nodes])
    y = total / tree.count.double()  # the mean rank of the trials through each node
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    names = action_names or [str(a) for a in range(int(tree.action.max()) + 1)]
    drawn = set()
    for node in range(1, len(tree.depth)):
        p, a = int(tree.parent[node]), int(tree.action[node])
        label = None if a in drawn else f"action {names[a]}"
        drawn.add(a)
        ax.plot(
            [int(tree.depth[p]), int(tree.depth[node])],
            [float(y[p]), float(y[node])],
            color=ACTION_COLOURS[a % len(ACTION_COLOURS)],
            lw=0.5 + 3 * float(tree.count[node]) / B,
            label=label,
        )
    ax.set_xlabel("step from the start state")
    ax.set_ylabel("trials (ordered by their action sequences)")
    ax.set_title(f"greedy policies of {B} trials from the start state", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def state_trajectories(
    states: torch.Tensor, lengths: torch.Tensor, trials, names=("x", "ẋ"), labels=None
):
    """Paths through state space (Fig. 6.3(b), 6.8): ``states`` (T, B, S), the first two
    state variables of each listed trial up to its length (``labels`` name the trials)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for i, b in enumerate(trials):
        n = int(lengths[b])
        label = f"trial {b}" if labels is None else labels[i]
        x, y = states[:n, b, 0].double().clone(), states[:n, b, 1].double().clone()
        # a periodic coordinate (the Modified Mountain Car's track, an angle) wraps: break
        # the line where either coordinate jumps by more than half its range
        jumps = torch.zeros(n, dtype=torch.bool)
        for c in (x, y):
            span = float(c.max() - c.min()) if n else 0.0
            jumps[1:] |= c.diff().abs() > 0.5 * span
        x[jumps], y[jumps] = float("nan"), float("nan")
        ax.plot(x, y, lw=0.8, label=label)
        ax.plot(states[0, b, 0], states[0, b, 1], "ko", ms=3)
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def policy_map(rollout, trial: int = 0, action_names=None, names=("x", "ẋ")):
    """The greedy action taken at every visited state of one trial (ch. 5.4)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    states, actions = rollout.states[:, trial], rollout.actions[:, trial]
    labels = action_names or [str(a) for a in range(int(actions.max()) + 1)]
    for a in torch.unique(actions).tolist():
        at = actions == a
        ax.scatter(states[at, 0], states[at, 1], s=4, color=ACTION_COLOURS[a % 5], label=labels[a])
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.legend(fontsize=7, title="greedy action", title_fontsize=7)
    fig.tight_layout()
    return fig


def draw_learning_curve(ax, records, scores, minimum_steps=None, thesis=None) -> None:
    """One learning-curve panel on ``ax``: goals per 1000 steps against training steps —
    the mean over trials, the band the best 10 % of trials (ranked by ``scores``) span,
    the best trial, the minimum time's rate as a ceiling, and the thesis's final figures
    (steps per goal: ``mean``, ``best_tenth``, ``best``) as markers. records: (R, B)."""
    records = torch.as_tensor(records, dtype=torch.float64)
    steps = torch.arange(1, len(records) + 1)  # thousands of steps
    ranked = torch.as_tensor(scores).argsort(descending=True)
    top = ranked[: max(1, round(0.1 * len(ranked)))]
    ax.fill_between(
        steps,
        records[:, top].amin(1),
        records[:, top].amax(1),
        alpha=0.2,
        label="best 10 % of trials (range)",
    )
    ax.plot(steps, records[:, top].mean(1), lw=1.0, label="best 10 % (mean)")
    ax.plot(steps, records.mean(1), label="mean over trials")
    ax.plot(steps, records[:, ranked[0]], lw=0.8, label="best trial")
    if minimum_steps is not None:
        ax.axhline(1000 / minimum_steps, color="k", ls="--", lw=0.8, label="minimum time")
    for key, marker in (("mean", "o"), ("best_tenth", "s"), ("best", "^")):
        if thesis and key in thesis:
            ax.plot(steps[-1], 1000 / thesis[key], marker, color="gray", ms=5)
    if thesis:
        ax.plot([], [], "o", color="gray", label="thesis (mean, best 10 %, best)")
    ax.set_xlabel("training steps (thousands)")
    ax.set_ylabel("goals per 1000 steps")
    ax.grid(alpha=0.3)


def learning_curve(records, scores, minimum_steps=None, thesis=None, title: str = ""):
    """:func:`draw_learning_curve` as a figure of its own."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    draw_learning_curve(ax, records, scores, minimum_steps, thesis)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def save_figure(figure, directory, name: str, writer=None) -> Path:
    """Write ``figure`` to ``directory/name.png`` and, given a TensorBoard ``SummaryWriter``,
    into its run as the figure ``name`` (``add_figure``); the figure is closed either way.
    Returns the file's path."""
    path = Path(directory) / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    if writer is not None:
        writer.add_figure(name, figure)  # closes it
    else:
        _pyplot().close(figure)
    return path


def outcome_prediction_figure(result: OutcomePrediction, thesis: str | None = None):
    """Fig. 4.11: how well a trial's outcome is told from its fixed points embedded over the
    first L steps — K-means (k = 2) true-positive rate of each class and the cross-validated
    logistic regression's balanced accuracy, against L."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(result.steps, result.kmeans_success, label="K-means: successful")
    ax.plot(result.steps, result.kmeans_failure, label="K-means: unsuccessful")
    ax.plot(result.steps, result.logistic_balanced, label="logistic (balanced, 5-fold)")
    ax.axhline(0.5, color="k", lw=0.6, ls=":")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("embedding length (steps)")
    ax.set_ylabel("accuracy")
    if thesis:
        ax.set_title(f"thesis: {thesis}", fontsize=7)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def outcome_components_figure(components: OutcomeComponents):
    """Fig. 4.12: principal components of the embedded fixed-point records as images —
    training steps across, the (cell, class) of the reduced state space down (cells by
    position, each split into stable / unstable / semi-stable rows): (a) the first
    component of the unsuccessful trials, (b) of the successful ones, (c) the first four of
    all trials with the variance each explains."""
    plt = _pyplot()
    overall = components.overall
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True, sharey=True)
    panels = [
        (components.unsuccessful, "(a) unsuccessful trials: component 1"),
        (components.successful, "(b) successful trials: component 1"),
    ] + [
        (overall[c], f"(c) all trials: component {c + 1} ({components.explained[c]:.0%})")
        for c in range(min(4, len(overall)))
    ]
    steps = components.steps.double() / 1000
    rows = components.positions.numel() * 3
    extent = (float(steps[0]), float(steps[-1]), rows - 0.5, -0.5)
    for ax, (weights, title) in zip(axes.flat, panels, strict=False):
        image = weights.permute(1, 2, 0).reshape(rows, -1).numpy()  # (cells·3, records)
        scale = float(abs(image).max()) or 1.0
        ax.imshow(image, aspect="auto", cmap="RdBu_r", vmin=-scale, vmax=scale, extent=extent)
        ax.set_title(title, fontsize=8)
    for ax in axes.flat[len(panels) :]:
        ax.axis("off")
    ticks = range(1, rows, 3)
    for ax in axes[:, 0]:
        ax.set_yticks(list(ticks), [f"{float(x):+.2f}" for x in components.positions])
        ax.set_ylabel("cell x (stable / unstable / semi-stable)", fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("training steps (thousands)")
    fig.tight_layout()
    return fig


def curves_over_training(curves: dict, ylabel: str, smooth: int = 1, reference=None):
    """Per learner, the mean over trials of a quantity recorded during training, with the
    band of its 10th–90th percentiles over trials. ``curves`` maps a learner's name to
    (steps (R,), values (R', B)), the values taken at the last R' steps; ``smooth``
    averages that many records; ``reference`` (name, value) draws a horizontal line."""
    if not curves:
        raise ValueError("curves must name at least one learner")
    shortest = min(len(values) for _, values in curves.values())
    if isinstance(smooth, bool) or not isinstance(smooth, int) or not 1 <= smooth <= shortest:
        raise ValueError(f"smooth must be an integer in [1, {shortest}], got {smooth!r}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name, (steps, values) in curves.items():
        values = torch.as_tensor(values, dtype=torch.float64).cpu()
        if smooth > 1:
            kernel = torch.ones(1, 1, smooth, dtype=torch.float64) / smooth
            values = torch.nn.functional.conv1d(values.T.unsqueeze(1), kernel).squeeze(1).T
        at = torch.as_tensor(steps, dtype=torch.float64)[-len(values) :] / 1000
        low, high = values.quantile(0.1, dim=1), values.quantile(0.9, dim=1)
        (line,) = ax.plot(at, values.mean(1), label=name)
        ax.fill_between(at, low, high, color=line.get_color(), alpha=0.15)
    if reference is not None:
        label, value = reference
        ax.axhline(value, color="k", ls="--", lw=0.8, label=label)
    ax.set_xlabel("training steps (thousands)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def mobility_curves(curves: dict, smooth: int = 1):
    """Fig. 5.7: attractor mobility over training — per learner the mobility events between
    successive fixed-point records (``FixedPointRecords.mobility``): ``curves`` maps a name
    to (record steps (R,), events (R − 1, B))."""
    return curves_over_training(curves, "mobility events per record", smooth)


def critic_comparison(curves: dict, optimum: float | None = None, smooth: int = 1):
    """Fig. 5.5: goals per 1000 steps over training for several critics (mean over trials,
    10th–90th percentile band): ``curves`` maps a name to its goal records (R, B), one per
    1000 steps; ``optimum`` the value-iteration rate as a ceiling."""
    steps = {name: torch.arange(1, len(r) + 1) * 1000 for name, r in curves.items()}
    return curves_over_training(
        {name: (steps[name], records) for name, records in curves.items()},
        "goals per 1000 steps",
        smooth,
        None if optimum is None else ("optimum (value iteration)", optimum),
    )


def _mark_fixed_points(ax, points: FixedPoints, trial: int, y: float = 0.0) -> None:
    for code, style in STYLE.items():
        at = points.location[trial][points.kind[trial] == code].double().cpu()
        if len(at):
            ax.plot(at, torch.full_like(at, y), ls="", ms=7, label=CLASS_NAMES[code], **style)


def fixed_point_analysis(grid, acceleration, points: FixedPoints, trial: int = 0):
    """Fig. 4.5: the car's acceleration at rest under the greedy policy, ẍ(x, 0) on the
    grid (``rl.analysis.rest_acceleration``, (B, G)), with the fixed points where it
    crosses zero marked by class. Stable points are where ẍ falls through zero."""
    plt = _pyplot()
    grid = torch.as_tensor(grid, dtype=torch.float64).cpu()
    acceleration = torch.as_tensor(acceleration, dtype=torch.float64)
    f = acceleration[trial].cpu()
    if f.shape != grid.shape:
        raise ValueError(
            f"acceleration must be (B, {len(grid)}) on the grid, got {tuple(acceleration.shape)}"
        )
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(grid, f, color="k", lw=1.0, marker=".", label="ẍ(x, 0) under the greedy policy")
    ax.axhline(0.0, color="gray", lw=0.6)
    _mark_fixed_points(ax, points, trial)
    ax.set_xlabel("x")
    ax.set_ylabel("ẍ at ẋ = 0")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def phase_portrait_figure(paths: torch.Tensor, trial: int = 0, points: FixedPoints | None = None):
    """Fig. 4.7, 4.9: one trial's closed-loop paths in the (x, ẋ) plane from many starts
    (``rl.analysis.phase_portrait``, (T, B, S, 2)), each start a dot, with the fixed points
    at rest marked."""
    if paths.dim() != 4 or paths.shape[-1] != 2:
        raise ValueError(f"paths must be (T, B, S, 2), got {tuple(paths.shape)}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    own = paths[:, trial].double().cpu()  # (T, S, 2)
    for s in range(own.shape[1]):
        (line,) = ax.plot(own[:, s, 0], own[:, s, 1], lw=0.7)
        ax.plot(own[0, s, 0], own[0, s, 1], "o", ms=3, color=line.get_color())
    if points is not None:
        _mark_fixed_points(ax, points, trial)
        ax.legend(fontsize=7)
    ax.set_xlabel("x")
    ax.set_ylabel("ẋ")
    fig.tight_layout()
    return fig


def echo_dynamics(phases, units, names=None):
    """Fig. 5.2: echo states through learning — per phase (a column), (a) the activations of
    a few chosen units (e.g. those the final readout weights most) and (b) the Q of the
    greedy action, over a greedy rollout of one trial. ``phases``: a list of (label, echo
    states (T, N), Q (T,)); ``units``: the unit indices to draw."""
    if not phases:
        raise ValueError("phases must hold at least one (label, echo states, Q) triple")
    plt = _pyplot()
    fig, axes = plt.subplots(
        2, len(phases), figsize=(4 * len(phases), 5), sharex=True, sharey="row", squeeze=False
    )
    for column, (label, echo, q) in enumerate(phases):
        echo, q = torch.as_tensor(echo).double().cpu(), torch.as_tensor(q).double().cpu()
        if echo.dim() != 2 or q.shape != echo.shape[:1]:
            raise ValueError(
                f"phase {label!r}: echo states must be (T, N) and Q (T,), got "
                f"{tuple(echo.shape)} and {tuple(q.shape)}"
            )
        top, bottom = axes[0, column], axes[1, column]
        for k, unit in enumerate(units):
            name = f"unit {unit}" if names is None else names[k]
            top.plot(echo[:, unit], lw=0.9, label=name)
        bottom.plot(q, color="k", lw=0.9)
        top.set_title(label, fontsize=9)
        bottom.set_xlabel("greedy steps")
    axes[0, 0].set_ylabel("(a) echo states")
    axes[1, 0].set_ylabel("(b) Q of the greedy action")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig
