"""Figures of the attractor analysis (ch. 4.4–4.5): bifurcation diagrams, the rest
acceleration with its fixed points, phase portraits and mobility over training."""

from __future__ import annotations

import torch

from ..analysis import (
    CLASS_NAMES,
    NONE,
    FixedPointRecords,
    FixedPoints,
)
from .common import STYLE, curves_over_training, pyplot


def bifurcation_diagram(
    records: FixedPointRecords, trial: int = 0, reference=None, goals: bool = True
):
    """Fixed points of one trial against training steps, marked by class (Fig. 4.6, 4.8),
    over its goals per 1000 steps; ``reference`` (x*, class name) pairs (e.g. the optimal
    policy's) are drawn as lines."""
    if not 0 <= trial < records.kind.shape[1]:
        raise ValueError(f"trial must be in [0, {records.kind.shape[1]}), got {trial}")
    plt = pyplot()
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


def _mark_fixed_points(ax, points: FixedPoints, trial: int, y: float = 0.0) -> None:
    for code, style in STYLE.items():
        at = points.location[trial][points.kind[trial] == code].double().cpu()
        if len(at):
            ax.plot(at, torch.full_like(at, y), ls="", ms=7, label=CLASS_NAMES[code], **style)


def fixed_point_analysis(grid, acceleration, points: FixedPoints, trial: int = 0):
    """Fig. 4.5: the car's acceleration at rest under the greedy policy, ẍ(x, 0) on the
    grid (``rl.analysis.rest_acceleration``, (B, G)), with the fixed points where it
    crosses zero marked by class. Stable points are where ẍ falls through zero."""
    plt = pyplot()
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
    plt = pyplot()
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


def mobility_curves(curves: dict, smooth: int = 1):
    """Fig. 5.7: attractor mobility over training — per learner the mobility events between
    successive fixed-point records (``FixedPointRecords.mobility``): ``curves`` maps a name
    to (record steps (R,), events (R − 1, B))."""
    return curves_over_training(curves, "mobility events per record", smooth)
