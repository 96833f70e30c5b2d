"""Planning with a known model: Q-iteration, value iteration, sample-based DP with linear FAs,
fuzzy Q-iteration on continuous models."""

from rltorch.planning.dp import (
    PlanningResult,
    greedy_steps_to_goal,
    q_iteration,
    sample_based_q_iteration,
    value_iteration,
)
from rltorch.planning.fuzzy import (
    FuzzyQResult,
    dc_motor_swing_up,
    fuzzy_memberships,
    fuzzy_q_iteration,
    pendulum_v1_returns,
)

__all__ = [
    "FuzzyQResult",
    "PlanningResult",
    "dc_motor_swing_up",
    "fuzzy_memberships",
    "fuzzy_q_iteration",
    "pendulum_v1_returns",
    "greedy_steps_to_goal",
    "q_iteration",
    "sample_based_q_iteration",
    "value_iteration",
]
