"""Online learning on finite MDPs: Q-learning, SARSA, online value iteration."""

from rltorch.learning.online import OnlineResult, OnlineVIResult, learn_online, online_value_iteration

__all__ = ["OnlineResult", "OnlineVIResult", "learn_online", "online_value_iteration"]
