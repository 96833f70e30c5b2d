"""rltorch: reinforcement learning for robot control with function approximators, on TorchRL."""

__version__ = "0.1.0"
