"""rltorch: reinforcement learning for robot control with function approximators, on TorchRL.

Layers, bottom to top; a module imports only from its own package and from packages of lower
layers (``tests/test_layers.py`` walks every import, lazy ones included), and nothing outside
``rltorch.training``, ``rltorch.report`` and ``rltorch.cli`` loads Hydra or OmegaConf:

1. ``errors``, ``choices``, ``compat``, ``deferred_compiler``, ``plots``, ``conf``: one error type, the
   allowed values, the TorchRL privates we touch, ``torch._dynamo`` loaded only when something
   compiles and MuJoCo / Ray only when used (installed by ``import rltorch``), figures, the Hydra configs (YAML)
2. ``settings`` (declared config fields), ``mdp`` (finite MDPs)
3. ``control``: PID
4. ``approximators`` (feature maps, heads, the action grid), ``exploration`` (schedules, policies)
5. ``envs``: the environments, their declared capabilities, ``build_env`` / ``env_info``
6. ``objectives``: the TorchRL losses; ``models``: models of the system and Dyna (deck 000 slide 57)
7. ``planning``, ``learning``: DP and fuzzy Q-iteration; online tabular / linear learners
8. ``lectures``: the decks' experiments as functions
9. ``algorithms``: the registry, the contract, one module per algorithm, their networks and buffers
10. ``training``: the Hydra app (config, trainer, hooks, collectors, checkpoints)
11. ``report``: reports over run directories
12. ``cli``: the console commands ``rltorch-train`` and ``rltorch-report``
"""

__version__ = "0.1.0"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "choices", "compat", "deferred_compiler", "plots", "conf"),
    ("settings", "mdp"),
    ("control",),
    ("approximators", "exploration"),
    ("envs",),
    ("objectives", "models"),
    ("planning", "learning"),
    ("lectures",),
    ("algorithms",),
    ("training",),
    ("report",),
    ("cli",),
)

from rltorch.deferred_compiler import install as _defer_dynamo  # noqa: E402

_defer_dynamo()
