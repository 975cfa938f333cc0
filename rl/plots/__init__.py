"""Figures of analysis results (matplotlib, the ``plot`` extra: imported only when a figure
is drawn). Each function takes results, not models, and returns a ``Figure``."""

from .attractors import (
    bifurcation_diagram,
    fixed_point_analysis,
    mobility_curves,
    phase_portrait_figure,
)
from .common import (
    curves_over_training,
    pyplot,
    save_figure,
)
from .echo import (
    echo_dynamics,
    echo_state_clusters,
    policy_map,
    policy_tree_figure,
    state_trajectories,
)
from .learning import (
    critic_comparison,
    draw_learning_curve,
    learning_curve,
    outcome_components_figure,
    outcome_prediction_figure,
)

__all__ = [
    "bifurcation_diagram",
    "critic_comparison",
    "curves_over_training",
    "draw_learning_curve",
    "echo_dynamics",
    "echo_state_clusters",
    "fixed_point_analysis",
    "learning_curve",
    "mobility_curves",
    "outcome_components_figure",
    "outcome_prediction_figure",
    "phase_portrait_figure",
    "policy_map",
    "policy_tree_figure",
    "pyplot",
    "save_figure",
    "state_trajectories",
]
