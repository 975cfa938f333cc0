"""Learning-curve figures for the chapter-6 harness: one panel per recipe
(:func:`rl.plots.draw_learning_curve`), written as ``{problem}{suffix}.png``."""

from __future__ import annotations

from pathlib import Path

from rl.plots import _pyplot, draw_learning_curve


def learning_curves(problem, results, minimum_steps, thesis, directory, suffix="") -> Path:
    plt = _pyplot()
    fig, axes = plt.subplots(
        1, len(results), figsize=(5 * len(results), 3.6), squeeze=False, sharey=True
    )
    for ax, r in zip(axes[0], results, strict=True):
        draw_learning_curve(ax, r["records"], r["ept"], minimum_steps, thesis)
        ax.set_title(f"{problem} {suffix.lstrip('-')} · {r['recipe']} ({r['trials']} trials)")
    for ax in axes[0][1:]:
        ax.set_ylabel("")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{problem}{suffix}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
