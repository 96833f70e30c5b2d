"""Objectives: the standard and averaging update rules, as functions and as TorchRL LossModules."""

from rltorch.objectives.actor_critic import ActorCriticLoss
from rltorch.objectives.approx_q import ApproxQLoss
from rltorch.objectives.functional import averaging_loss, bootstrap_value, standard_loss, td_target

__all__ = [
    "ActorCriticLoss",
    "ApproxQLoss",
    "averaging_loss",
    "bootstrap_value",
    "standard_loss",
    "td_target",
]
