"""Learning curves (Fig. 5.5, 6.3, 6.6) and the outcome-prediction figures (ch. 4.6)."""

from __future__ import annotations

import torch

from ..analysis import (
    OutcomeComponents,
    OutcomePrediction,
)
from .common import curves_over_training, pyplot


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
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    draw_learning_curve(ax, records, scores, minimum_steps, thesis)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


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


def outcome_prediction_figure(result: OutcomePrediction, thesis: str | None = None):
    """Fig. 4.11: how well a trial's outcome is told from its fixed points embedded over the
    first L steps — K-means (k = 2) true-positive rate of each class and the cross-validated
    logistic regression's balanced accuracy, against L."""
    plt = pyplot()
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
    plt = pyplot()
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
