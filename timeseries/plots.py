"""Figures of time-series results (matplotlib, the ``plot`` extra: imported only when a
figure is drawn). Each function takes results, not models, and returns a ``Figure``."""

from __future__ import annotations

from collections.abc import Sequence

import torch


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


def closed_loop_attractor(
    prediction: torch.Tensor,
    truth: torch.Tensor,
    *,
    dt: float,
    lyapunov_exponent: float,
    valid: float | None = None,
    names: Sequence[str] = ("x", "y", "z"),
):
    """An autonomous run against the truth: the (x, z) projection of both attractors, and
    x against time in Lyapunov times with the valid time marked. prediction, truth: (T, 3)."""
    if prediction.dim() != 2 or prediction.shape != truth.shape or prediction.shape[-1] < 3:
        raise ValueError(
            f"prediction and truth must both be (T, ≥ 3), got {tuple(prediction.shape)} and "
            f"{tuple(truth.shape)}"
        )
    plt = pyplot()
    p, t = prediction.detach().double().cpu(), truth.detach().double().cpu()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8), width_ratios=(1, 2))
    left.plot(t[:, 0], t[:, 2], lw=0.4, color="k", label="truth")
    left.plot(p[:, 0], p[:, 2], lw=0.4, color="tab:red", alpha=0.8, label="closed loop")
    left.set_xlabel(names[0])
    left.set_ylabel(names[2])
    left.legend(fontsize=7, loc="upper right")
    times = torch.arange(len(t)) * dt * lyapunov_exponent
    right.plot(times, t[:, 0], lw=0.8, color="k", label="truth")
    right.plot(times, p[:, 0], lw=0.8, color="tab:red", label="closed loop")
    if valid is not None:
        right.axvline(valid, color="tab:blue", ls="--", lw=0.8, label=f"valid time {valid:.1f}")
    right.set_xlabel("Lyapunov times")
    right.set_ylabel(names[0])
    right.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def t_closed_against_components(cells, thesis: dict | None = None):
    """Mean T_closed against the number of mixture components K, one line per reservoir
    size N, error bars the spread over reservoirs (Fig. 7.2–7.3). ``cells``: the
    :func:`~timeseries.sweep` results."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for n in sorted({c.size for c in cells}):
        row = sorted((c for c in cells if c.size == n), key=lambda c: c.components)
        ax.errorbar(
            [c.components for c in row],
            [c.mean for c in row],
            yerr=[c.std for c in row],
            marker="o",
            capsize=3,
            label=f"N = {n}",
        )
    for label, value in (thesis or {}).items():
        ax.axhline(value, ls=":", lw=0.8, color="k")
        ax.annotate(label, (ax.get_xlim()[0], value), fontsize=7, va="bottom")
    ax.set_xticks(sorted({c.components for c in cells}))
    ax.set_xlabel("mixture components K")
    ax.set_ylabel("T_closed (steps)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def open_loop_error_against_components(rows: Sequence[dict]):
    """Fig. 7.4: open-loop (one-step) training and test MSE of a mixture of readouts against
    its number of components K, in two panels on log axes. ``rows``: dicts with keys ``K``,
    ``train_mse`` and ``test_mse`` (as ``examples/mackey_glass_mor.py`` writes them)."""
    missing = [key for key in ("K", "train_mse", "test_mse") if rows and key not in rows[0]]
    if not rows or missing:
        raise ValueError(
            f"rows must be a non-empty list of dicts with K, train_mse and test_mse; got "
            f"{len(rows)} rows" + (f" missing {missing}" if missing else "")
        )
    plt = pyplot()
    rows = sorted(rows, key=lambda row: row["K"])
    ks = [row["K"] for row in rows]
    fig, panels = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, title in zip(
        panels, ("train_mse", "test_mse"), ("(a) training error", "(b) test error"), strict=True
    ):
        ax.plot(ks, [row[key] for row in rows], marker="o")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("mixture components K")
        ax.set_ylabel("one-step MSE")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def echo_response(times: torch.Tensor, inputs: torch.Tensor, states: torch.Tensor, units: int = 8):
    """Fig. 5.1: the echoes of two input sequences in identical reservoirs — per sequence a
    panel of its input and the first ``units`` unit activations over time, and a panel of
    the distance between the two states (log scale). times: (T,); inputs: (2, T); states:
    (2, T, N)."""
    if states.dim() != 3 or states.shape[0] != 2 or inputs.shape != states.shape[:2]:
        raise ValueError(
            f"states must be (2, T, N) and inputs (2, T), got {tuple(states.shape)} and "
            f"{tuple(inputs.shape)}"
        )
    plt = pyplot()
    t = times.detach().double().cpu()
    x, u = states.detach().double().cpu(), inputs.detach().double().cpu()
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for ax, name, k in zip(axes[:2], ("A", "B"), range(2), strict=True):
        ax.plot(t, x[k, :, :units], lw=0.8)
        ax.set_ylabel(f"reservoir {name}: units 1–{units}", fontsize=8)
        reach = float(x[:, :, :units].abs().max()) or 1.0
        ax.set_ylim(-1.1 * reach, 1.1 * reach)  # symmetric, so both zeros line up
        drive = ax.twinx()  # the input on its own scale
        drive.fill_between(t, u[k], color="k", alpha=0.25, lw=0)
        drive.set_ylabel("input (shaded)", fontsize=8)
        scale = float(u.abs().max()) or 1.0
        drive.set_ylim(-1.1 * scale, 1.1 * scale)
    gap = (x[0] - x[1]).norm(dim=-1)
    axes[2].semilogy(t, gap.clamp_min(1e-18), color="tab:red")
    axes[2].set_ylabel("‖x_A − x_B‖ (1e-18: equal)", fontsize=8)
    axes[2].set_xlabel("time (s)")
    fig.tight_layout()
    return fig
