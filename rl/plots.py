"""Figures of analysis results (matplotlib, the ``plot`` extra: imported only when a figure
is drawn). Each function takes results, not models, and returns a ``Figure``."""

from __future__ import annotations

import torch

from .analysis import CLASS_NAMES, NONE, SEMI_STABLE, STABLE, UNSTABLE, FixedPointRecords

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
    steps = (
        records.steps.double()
        .repeat_interleave(records.kind.shape[-1])
        .view(len(records.steps), -1)
    )
    kind, location = records.kind[:, trial], records.location[:, trial]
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
