"""Figures of the chapter-6 harness: learning curves, one panel per recipe
(:func:`rl.plots.draw_learning_curve`), written as ``{problem}{suffix}.png``; each recipe's
policy tree from the start state and its best trials' paths."""

from __future__ import annotations

from pathlib import Path

import torch

from rl.plots import draw_learning_curve, policy_tree_figure, pyplot, state_trajectories

from .scoring import STATE_NAMES


def learning_curves(problem, results, minimum_steps, thesis, directory, suffix="") -> Path:
    plt = pyplot()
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


def policy_figures(problem_name: str, results, directory) -> list[Path]:
    """Each recipe's policy tree from the start state and its best trials' paths."""
    plt = pyplot()
    paths = []
    for r in results:
        found = r["episodes"]
        actions, lengths = torch.tensor(found["actions"]), torch.tensor(found["lengths"])
        states = torch.tensor(found["best_states"])
        stem = Path(directory) / f"{problem_name}-{r['recipe']}"
        figures = {
            "policy-tree": policy_tree_figure(actions, lengths, ["−1", "0", "+1"]),
            "trajectories": state_trajectories(
                states,
                lengths[found["best_trials"]],
                range(states.shape[1]),
                STATE_NAMES[problem_name],
                labels=[f"trial {b}" for b in found["best_trials"]],
            ),
        }
        stem.parent.mkdir(parents=True, exist_ok=True)
        for name, figure in figures.items():
            paths.append(stem.with_name(f"{stem.name}-{name}.png"))
            figure.savefig(paths[-1], dpi=120)
            plt.close(figure)
    return paths
