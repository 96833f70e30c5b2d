"""The allowed values of every choice in the library, in one torch-free place.

The modules that implement a choice import its tuple from here, and the training app's config
check (``rltorch.training.config.CHOICE_RULES``) refuses any other value before anything is built.
"""

from __future__ import annotations

UPDATES = ("standard", "averaging")  # the gradient rule (deck 000 slide 41) or deck 001's averaging rule
TARGETS = ("q_learning", "sarsa", "expected_sarsa")
TRUNK_MODES = ("frozen", "averaging", "standard")
LOSS_FUNCTIONS = ("l2", "smooth_l1")
REDUCTIONS = ("mean", "sum", "per_parameter")
TARGET_UPDATES = ("hard", "soft", "none")
OPTIMIZERS = ("adam", "sgd")
SAMPLERS = ("uniform", "prioritized")
HER_STRATEGIES = ("future", "final", "episode", "random")
ACTOR_RULES = ("deck", "cacla", "cacla_var")
ADVANTAGE_FEATURES = ("compatible", "plain")  # the natural actor-critic's advantage critic A_w(x, u)
NATURAL_GRADIENTS = (
    "incremental",
    "episodic",
    "lstd",
)  # algo=nac: Bhatnagar et al. 2009; Peters & Schaal 2008
EPISODIC_BASELINES = ("constant", "critic")  # the episodic regression's baseline: J alone or V(x_0) + J
ESTIMATORS = ("td0", "td_lambda")
REPLAY_LOSSES = ("ddpg", "td3")
SCHEDULES = ("constant", "linear", "exponential", "glie")
LR_SCHEDULES = ("constant", "linear", "cosine")  # algo.lr_schedule.schedule
ACTIVATIONS = ("relu", "tanh", "elu", "softplus")
OUTPUTS = (*ACTIVATIONS, "softmax", "normalized_relu")
AVERAGING_OUTPUTS = ("softmax", "normalized_relu")
INITS = ("zeros", "uniform", "normal")
SQUASHES = ("clip", "tanh")
COLLECTOR_BACKENDS = ("local", "async", "ray")
MODELS = ("mlp_ensemble", "local_linear", "exact")  # model=: learned (ensemble, local linear) or exact
ACTOR_GRADIENTS = ("critic", "model")  # algo.actor_gradient: dQ/du from the critic or the model (SVG(1))
TRACKERS = ("none", "csv", "mlflow", "wandb")  # logger.tracker: an experiment tracker beside TensorBoard
WANDB_MODES = ("offline", "online")
OBJECTIVES = ("judged.return_mean", "judged.success_rate", "eval.return_mean", "eval.success_rate")
EVAL_SUCCESS = ("last", "held")  # eval.success: at the last step, or held from eval.success_from
DTYPES = ("float32", "float64")  # precision of a planning iterate
OPTIMIZER_KERNELS = ("foreach", "fused")  # train.optimizer_kernels: torch's multi-tensor or fused steps
PRECISIONS = (
    "fp32",
    "bf16",
)  # train.precision: the updates' matrix products in float32 or bfloat16 (autocast)
