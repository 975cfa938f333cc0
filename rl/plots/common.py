"""What every figure shares: matplotlib on a non-interactive backend, the class
markers, saving, and curves over training."""

from __future__ import annotations

from pathlib import Path

import torch

from ..analysis import (
    SEMI_STABLE,
    STABLE,
    UNSTABLE,
)

STYLE = {
    STABLE: dict(marker="o", color="tab:blue"),
    UNSTABLE: dict(marker="x", color="tab:red"),
    SEMI_STABLE: dict(marker="^", color="tab:green"),
}


def pyplot():
    """matplotlib.pyplot on a non-interactive backend (Agg unless a notebook's inline one is
    active); a clear ImportError naming the ``plot`` extra without matplotlib."""
    try:
        import matplotlib
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("figures need matplotlib: pip install 'torch-esn[plot]'") from error
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
        pyplot().close(figure)
    return path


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
    plt = pyplot()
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
