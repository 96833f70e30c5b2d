"""Planning with a known model: Q-iteration, value iteration, sample-based DP with linear FAs."""

from rltorch.planning.dp import (
    PlanningResult,
    greedy_steps_to_goal,
    q_iteration,
    sample_based_q_iteration,
    value_iteration,
)

__all__ = [
    "PlanningResult",
    "greedy_steps_to_goal",
    "q_iteration",
    "sample_based_q_iteration",
    "value_iteration",
]
