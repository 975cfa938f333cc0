"""Analysis of learned policies and echo states, batched over a critic's trials.

- :mod:`~rl.analysis.attractors` — closed-loop fixed points of the Mountain Car at rest,
  their stability classes (eq. 4.4) and their mobility during training (ch. 4.4–4.5,
  Fig. 4.5–4.8); the probe of a position-only ESN critic (ch. 5.2.1).
- :mod:`~rl.analysis.outcomes` — trial-outcome prediction from those records (ch. 4.6).
- :mod:`~rl.analysis.echo_maps` — greedy rollouts and echo-state maps (ch. 5.4, Fig. 5.6).
- :mod:`~rl.analysis.policy_trees` — greedy episodes from the start state and their policy
  trees (ch. 6, Fig. 6.4, 6.7).
"""

from .attractors import (
    CLASS_NAMES,
    NONE,
    SEMI_STABLE,
    STABLE,
    THESIS_GRID,
    UNSTABLE,
    FixedPointRecords,
    FixedPoints,
    Policy,
    check_grid,
    classify,
    closed_loop_acceleration,
    fixed_points,
    greedy_policy,
    mobility_events,
    phase_portrait,
    probe_fixed_points,
    record_fixed_points,
    rest_acceleration,
    sign_changes,
)
from .echo_maps import (
    EchoStateMap,
    GreedyRollout,
    echo_state_map,
    explained_by_clusters,
    greedy_rollout,
    greedy_steps,
)
from .outcomes import (
    OutcomeComponents,
    OutcomePrediction,
    embed,
    natural_break,
    outcome_components,
    predict_outcomes,
)
from .policy_trees import (
    Episodes,
    PolicyTree,
    action_runs,
    greedy_episodes,
    policy_tree,
)

__all__ = [
    "CLASS_NAMES",
    "NONE",
    "SEMI_STABLE",
    "STABLE",
    "THESIS_GRID",
    "UNSTABLE",
    "EchoStateMap",
    "Episodes",
    "FixedPointRecords",
    "FixedPoints",
    "GreedyRollout",
    "OutcomeComponents",
    "OutcomePrediction",
    "Policy",
    "PolicyTree",
    "action_runs",
    "check_grid",
    "classify",
    "closed_loop_acceleration",
    "echo_state_map",
    "embed",
    "explained_by_clusters",
    "fixed_points",
    "greedy_episodes",
    "greedy_policy",
    "greedy_rollout",
    "greedy_steps",
    "mobility_events",
    "natural_break",
    "outcome_components",
    "phase_portrait",
    "policy_tree",
    "predict_outcomes",
    "probe_fixed_points",
    "record_fixed_points",
    "rest_acceleration",
    "sign_changes",
]
