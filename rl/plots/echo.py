"""Figures of echo states and policies: echo-state clusters and maps (ch. 5.4), policy
trees and state trajectories of greedy episodes (ch. 6), echo dynamics."""

from __future__ import annotations

import torch

from .common import pyplot

ACTION_COLOURS = ("tab:red", "tab:gray", "tab:blue", "tab:green", "tab:purple")


def echo_state_clusters(rollout, echo_map, trial: int = 0, names=("x", "ẋ")):
    """The true states a trial visited, coloured by the K-means cluster of the echo state
    formed there (Fig. 5.6): clusters that separate along ẋ show the reservoir holding the
    velocity its input lacks."""
    B = rollout.states.shape[1]
    if not 0 <= trial < B:
        raise ValueError(f"trial must be in [0, {B}), got {trial}")
    plt = pyplot()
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


def policy_tree_figure(actions: torch.Tensor, lengths: torch.Tensor, action_names=None):
    """Greedy action sequences from one start state as a tree (Fig. 6.4, 6.7): a node per
    distinct prefix at each step, edges coloured by the action and as thick as the number
    of trials that take them; trials are stacked in the lexicographic order of their
    sequences, so trials that act alike share branches."""
    from ..analysis import policy_tree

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
    plt = pyplot()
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
    plt = pyplot()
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
    plt = pyplot()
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


def echo_dynamics(phases, units, names=None):
    """Fig. 5.2: echo states through learning — per phase (a column), (a) the activations of
    a few chosen units (e.g. those the final readout weights most) and (b) the Q of the
    greedy action, over a greedy rollout of one trial. ``phases``: a list of (label, echo
    states (T, N), Q (T,)); ``units``: the unit indices to draw."""
    if not phases:
        raise ValueError("phases must hold at least one (label, echo states, Q) triple")
    plt = pyplot()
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
