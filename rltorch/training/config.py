"""Typed configs of the training app: every key is declared (and documented) once, here.

``register_configs()`` stores the schemas in Hydra's ConfigStore; the YAML files under ``conf/``
extend them (``defaults: [/schema/<group>/<name>@_here_]``), so an unknown key, a wrong type or a missing value
fails at composition with Hydra's one-line error naming the key. ``train()`` accepts any
OmegaConf node of this shape (a composed Hydra config or ``OmegaConf.structured(Config)``).

Groups: ``env``, ``algo`` (one schema per algorithm, so ``algo=actor_critic`` only accepts the
actor-critic's keys), ``approximator`` (the value function; one schema per kind, so
``approximator=rbf`` only accepts RBF keys), ``actor`` (the actor-critics' policy, the same
schemas), ``logger``, and ``experiment`` presets (``# @package _global_`` files).

This module imports no torch: ``--help``, ``--cfg job`` and composition errors answer at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    name: str = "pendulum"  # a registered env: rltorch.envs.ENVIRONMENTS (pendulum, gym_pendulum, ...)
    num_envs: int = 16  # copies stepped together (batch_size of a torch env, num_envs of a gym one)
    max_steps: int | None = None  # episode length (truncation); null keeps the env's default
    num_actions: int = 5  # discrete actions per action dimension (grid incl. the bounds, slide 37)
    kwargs: dict[str, Any] = field(default_factory=dict)  # extra env constructor arguments


@dataclass
class ExplorationConfig:
    schedule: str = "linear"  # constant | linear | exponential | glie (formulas: rltorch.exploration)
    start: float = 1.0  # eps_0
    end: float = 0.05  # the final eps of linear and the floor of exponential (glie has no floor)
    steps: int = 3_000  # env steps S: linear reaches `end` at S, exponential at S; glie eps_0 / (1 + k / S)


@dataclass
class HERConfig:
    """Hindsight experience replay (Andrychowicz et al. 2017) for goal-conditioned envs (Fetch)."""

    enabled: bool = False  # relabel sampled goals (needs an env with desired_goal / achieved_goal)
    strategy: str = "future"  # future (a later achieved goal of the episode) | final | episode | random
    ratio: float = 0.8  # share of each minibatch relabelled: 0.8 = 4 relabelled goals per real one


@dataclass
class ApproxQConfig:
    """Approximate Q-learning with experience replay (deck 000 slides 36-45)."""

    name: str = "approx_q"  # the algorithm (one of ALGORITHM_SCHEMAS)
    update: str = "standard"  # standard (gradient rule, slide 41) | averaging (deck 001, normalized phi)
    target: str = "q_learning"  # q_learning (max_u') | sarsa (u' ~ behaviour policy) | expected_sarsa
    gamma: float = 0.98  # discount factor
    reward_scale: float = 0.1  # learn on r * reward_scale (Q in scaled units; greedy policy unchanged)
    lr: float = 2e-3  # learning rate alpha
    optimizer: str = "adam"  # adam | sgd
    head_optimizer: str | None = None  # optimizer of the head theta: adam | sgd; null = algo.optimizer
    head_lr: float | None = None  # learning rate of the head theta; null = algo.lr (trunk keeps algo.lr)
    batch_size: int = 256  # transitions per update
    buffer_size: int = 100_000  # replay buffer capacity (transitions; oldest overwritten)
    sampler: str = "uniform"  # uniform (RandomSampler); prioritized is unavailable on this torchrl build
    learning_starts: int = 1_000  # env steps of uniformly random actions before the first update
    updates_per_step: float = 0.25  # gradient updates per env step (fractions accumulate across batches)
    frames_per_batch: int = 128  # env steps per collector batch (over all copies) between update rounds
    target_update: str = "soft"  # hard (copy every target_period updates) | soft (Polyak, tau) | none
    target_period: int = 500  # updates between hard target copies
    tau: float = 0.01  # Polyak factor: theta_target <- (1 - tau) theta_target + tau theta
    double_q: bool = False  # double Q-learning: argmax by the online net, value by the target net
    reduction: str = "mean"  # mean | sum (sum + sgd: per-sample lr * w_i (y - theta)) | per_parameter (averaging: each head entry steps toward the w-weighted mean of its batch targets)
    loss_function: str = "l2"  # l2 (the deck's rule) | smooth_l1 (Huber, standard update only)
    trunk: str = "standard"  # learned trunk under update=averaging: frozen | averaging | standard
    grad_clip: float | None = 10.0  # max global gradient norm; null disables clipping
    input_norm: bool = False  # networks read (x - mean) / std of all inputs seen, clipped to +-input_clip
    input_clip: float = 5.0  # clip of the normalised inputs (HER baselines: 5)
    her: HERConfig = field(default_factory=HERConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)


@dataclass
class SigmaConfig(ExplorationConfig):
    """The Gaussian exploration std sigma_k (slide 50), as a fraction of the action half-range
    (high - low) / 2, following the same schedules as epsilon."""

    schedule: str = "constant"
    start: float = 0.3
    end: float = 0.05
    steps: int = 100_000
    random_prob: float = (
        0.0  # probability of a uniformly random action instead (HER baselines' random_eps 0.3)
    )


@dataclass
class ActorCriticConfig:
    """Deck 000's Gaussian-exploration actor-critic, online (slides 47-52).

    u_k = clip(h(x_k) + N(0, sigma_k^2)); Delta_k = r_{k+1} + gamma V(x_{k+1}) - V(x_k) (zero
    bootstrap at termination only); critic theta <- theta + alpha_critic Delta_k dV/dtheta (or the
    averaging rule); actor vartheta <- vartheta + alpha_actor [u_k - h(x_k)] w_k dh/dvartheta with
    w_k = Delta_k (deck), [Delta_k > 0] (CACLA) or repeated ceil(Delta_k / sqrt(var_k)) times
    (CACLA+Var). One update per collector batch, on all env copies at once (env.num_envs = 1
    and frames_per_batch = 1 is the lecture's algorithm exactly). The critic approximator is the
    ``approximator`` group, the actor's the ``actor`` group.
    """

    name: str = "actor_critic"  # the algorithm (one of ALGORITHM_SCHEMAS)
    actor_rule: str = "deck"  # deck (w = Delta, slide 51) | cacla (w = [Delta > 0]) | cacla_var (repeat ceil(Delta / sqrt(var)) times)
    update: str = "standard"  # the critic's rule: standard (gradient, slide 49) | averaging (deck 001; normalized features)
    estimator: str = "td0"  # td0 (slide 52) | td_lambda (TorchRL's TD(lambda) over each copy's frames_per_batch / num_envs steps)
    lmbda: float = 0.9  # lambda of estimator=td_lambda
    gamma: float = 0.98  # discount factor
    reward_scale: float = 0.1  # learn on r * reward_scale
    critic_lr: float = 1e-3  # alpha_critic (slide 52: actor and critic have their own rates)
    actor_lr: float = 1e-3  # alpha_actor
    optimizer: str = "adam"  # adam | sgd (sgd is the deck's plain gradient step)
    actor_squash: str = (
        "clip"  # clip (h = phi^T vartheta, clipped when acting) | tanh (h = mid + half tanh(phi^T vartheta))
    )
    actor_odd: bool = False  # h(-x) = -h(x) by construction, h = (g(x) - g(-x)) / 2: for plants symmetric under (x, u) -> (-x, -u) (cart-pole, pendulums); needs symmetric action bounds
    var_beta: float = 0.001  # CACLA+Var: var <- (1 - beta) var + beta Delta^2
    var_init: float = 1.0  # CACLA+Var: var_0
    max_repeats: int = 20  # CACLA+Var: cap on ceil(Delta / sqrt(var)) per update
    frames_per_batch: int = 16  # env steps per update over all copies (num_envs x steps per copy)
    learning_starts: int = 0  # env steps of uniformly random actions before the first update
    grad_clip: float | None = 10.0  # max global gradient norm per network; null disables clipping
    input_norm: bool = False  # networks read (x - mean) / std of all inputs seen, clipped to +-input_clip
    input_clip: float = 5.0  # clip of the normalised inputs
    exploration: SigmaConfig = field(default_factory=SigmaConfig)


@dataclass
class ReplayActorCriticConfig:
    """The replay (off-policy) form: a Q-critic Q(x, u), the actor moved along dQ/du (DDPG / TD3).

    DDPG or TD3 losses (``DeterministicActorCriticLoss``) on minibatches from a uniform replay buffer, target
    networks by Polyak averaging, the same Gaussian exploration and approximators as the online
    actor-critic (the critic reads [state, action]).
    """

    name: str = "actor_critic_replay"  # the algorithm (one of ALGORITHM_SCHEMAS)
    loss: str = "td3"  # ddpg | td3 (twin critics, target smoothing, delayed actor)
    gamma: float = 0.98  # discount factor
    reward_scale: float = 0.1  # learn on r * reward_scale
    critic_lr: float = 1e-3  # critic learning rate (Adam)
    actor_lr: float = 1e-3  # actor learning rate (Adam)
    actor_squash: str = "tanh"  # tanh | clip (see algo=actor_critic)
    actor_odd: bool = False  # h(-x) = -h(x) by construction (see algo=actor_critic)
    batch_size: int = 256  # transitions per update
    buffer_size: int = 200_000  # replay buffer capacity (transitions)
    learning_starts: int = 1_000  # env steps of uniformly random actions before the first update
    updates_per_step: float = 1.0  # gradient updates per env step (fractions accumulate across batches)
    frames_per_batch: int = 16  # env steps per collector batch (over all copies) between update rounds
    tau: float = 0.005  # Polyak factor of the target networks
    policy_delay: int = 2  # td3: actor and target updates every policy_delay critic updates
    policy_noise: float = 0.2  # td3: target smoothing noise std (fraction of the action half-range)
    noise_clip: float = 0.5  # td3: clip of the smoothing noise (fraction of the action half-range)
    grad_clip: float | None = None  # max global gradient norm per network; null disables clipping
    action_l2: float = 0.0  # actor loss + action_l2 * mean((h(x) - mid) / half)^2 (HER baselines: 1.0)
    target_low: float | None = (
        None  # clip the TD target y from below; null = no clip (HER baselines: -1 / (1 - gamma))
    )
    target_high: float | None = None  # clip y from above; null = no clip (HER baselines: 0 for rewards <= 0)
    input_norm: bool = False  # networks read (x - mean) / std of all inputs seen, clipped to +-input_clip
    input_clip: float = 5.0  # clip of the normalised inputs (HER baselines: 5)
    her: HERConfig = field(default_factory=HERConfig)
    exploration: SigmaConfig = field(default_factory=lambda: SigmaConfig(start=0.1))


@dataclass
class FuzzyQIterationConfig:
    """Fuzzy Q-iteration (deck 000 slides 22, 38-40): a planner. The Q of ``approximator=fuzzy``
    (theta_{i,u} at the cores x_i) is computed from the env's own model by sweeps of the averaging
    backup theta_{i,u} <- r(x_i, u) + gamma^k max_u' sum_j phi_j(f^k(x_i, u)) theta_{j,u'}; no env
    steps. The step of its logs, evaluations and checkpoints is the sweep count."""

    name: str = "fuzzy_q_iteration"
    gamma: float = 0.99  # discount per model step
    reward_scale: float = 1.0  # plan on r * reward_scale
    substeps: int = 1  # model steps per decision (the action held k steps; evaluation decides every step)
    tol: float = 1e-6  # stop when max |theta_new - theta| / max(1, max |theta_new|) <= tol
    max_sweeps: int = 20_000  # stop after this many sweeps at the latest
    dtype: str = "float32"  # float32 | float64: the precision of the planning iterate


@dataclass
class ApproximatorConfig:
    name: str = MISSING  # mlp | averaging_mlp | prototype_rbf | rbf | fuzzy | cmac | one_hot
    init: str = "zeros"  # head theta init: zeros | uniform | normal
    init_std: float = 0.01  # std of init=normal
    init_low: float = 0.0  # bounds of init=uniform
    init_high: float = 0.0


@dataclass
class MLPConfig(ApproximatorConfig):
    """Q(x) = phi(x; w)^T theta with an MLP trunk reading the observation scaled to [-1, 1]."""

    name: str = "mlp"
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # trunk layer sizes (the last = features N)
    activation: str = "relu"  # relu | tanh | elu | softplus
    init: str = "normal"
    init_std: float = 0.1


@dataclass
class AveragingMLPConfig(MLPConfig):
    """An MLP trunk whose output weights are nonnegative and sum to one (averaging network)."""

    name: str = "averaging_mlp"
    output: str = "softmax"  # softmax | normalized_relu
    temperature: float = 1.0  # softmax temperature
    init: str = "zeros"


@dataclass
class PrototypeRBFConfig(MLPConfig):
    """A normalised RBF network on a learned embedding (averaging network with local prototypes):
    w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2 T)), trainable centres c_i and widths s_i."""

    name: str = "prototype_rbf"
    hidden: list[int] = field(
        default_factory=lambda: [64]
    )  # embedding MLP layers; [] = the scaled input itself
    num_prototypes: int = 256  # prototypes N (>= 2): the head has N x M entries
    embedding_dim: int = 2  # size of the embedding e(x) the centres live in (ignored for hidden=[])
    width: float = 0.1  # initial RBF width s_i in embedding units (trainable)
    temperature: float = 1.0  # T > 0 divides the logits; T -> 0 makes w one-hot (tabular)
    top_k: int = 0  # keep the k largest weights, renormalised; 0 keeps all
    temperature_end: float | None = None  # T reached after temperature_updates (geometric); null: T
    temperature_updates: int = 10_000  # updates over which T moves to temperature_end
    trunk_updates: int = 0  # updates the trunk trains for, then stays fixed; 0: always trains
    bounded: bool = False  # e(x) = tanh(MLP(x)) in [-1, 1]^d, where the centres start (hidden=[]: no-op)
    load_balance: float = 0.0  # lambda >= 0: + lambda (N sum_i wbar_i^2 - 1), wbar the batch-mean w
    init: str = "zeros"


@dataclass
class GridConfig(ApproximatorConfig):
    """Grid approximators on the physical state: the box they cover (default: the env's state box)."""

    state_low: list[float] | None = None  # low corner of the grid per state dimension; null = the env's
    state_high: list[float] | None = None  # high corner (states outside are clamped to the box)


@dataclass
class RBFConfig(GridConfig):
    """Gaussian RBFs on a grid over the physical state (angle periodic), deck 000 slide 38."""

    name: str = "rbf"
    num_centers: list[int] = field(default_factory=lambda: [11, 11])  # centres per state dimension
    width: float | None = None  # RBF width in state units; null = the grid spacing per dimension
    normalized: bool = True  # divide by the sum of the RBFs


@dataclass
class FuzzyConfig(GridConfig):
    """Triangular fuzzy partition on the physical state, deck 000 slide 38."""

    name: str = "fuzzy"
    num_points: list[int] = field(default_factory=lambda: [15, 15])  # cores per state dimension


@dataclass
class CMACConfig(GridConfig):
    """CMAC / tile coding on the physical state, deck 001."""

    name: str = "cmac"
    tiles: list[int] = field(default_factory=lambda: [10, 10])  # tiles per dimension in each tiling
    tilings: int = 8  # shifted tilings


@dataclass
class OneHotConfig(ApproximatorConfig):
    """The tabular representation of a finite env (reads the state index)."""

    name: str = "one_hot"


@dataclass
class LoggerConfig:
    tensorboard: bool = True  # write TensorBoard event files into <run_dir>/tensorboard
    scalars_every: int = 1_000  # env steps between scalar logs (losses, TD error, Q, norms, rates)
    histograms_every: int = 10_000  # env steps between parameter histograms; 0 disables
    surfaces_every: int = 10_000  # env steps between value / policy surface images; 0 disables
    video: bool = True  # video of one evaluation episode at the end (envs with a renderer)
    video_every: int = 0  # env steps between evaluation videos during training; 0 = only at the end
    progress: bool | None = None  # progress bar; null = only when stdout is a terminal


@dataclass
class CheckpointConfig:
    every: int = 10_000  # env steps between checkpoints (one is always written at the end)
    keep: int = 2  # newest checkpoints kept on disk


@dataclass
class EvalConfig:
    every: int = 2_000  # env steps between greedy evaluations; 0 = only at the end
    episodes: int = 16  # episodes per evaluation, run in parallel on a batched copy of the env
    seed: int = 12_345  # seed of the evaluation env (the same start states at every evaluation)
    # constructor arguments of the evaluation env over env.kwargs (e.g. its start distribution)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    keep_best: bool = False  # save the best-evaluated policy (success, then return): checkpoints/best.pt


@dataclass
class TrainConfig:
    total_steps: int = 30_000  # env steps (over all copies) of the run
    stop_return: float | None = None  # stop early once an evaluation's mean return reaches this; null = never
    stop_success_rate: float | None = None  # stop once an evaluation's success rate reaches this (goal envs)
    time_limit_s: float | None = None  # stop once the run's wall time (all segments) reaches this; null: none
    num_threads: int = 1  # torch intra-op threads (small nets on a shared CPU: 1 is fastest)
    device: str = "cpu"  # torch device of the networks and the collector


@dataclass
class CollectorConfig:
    """Where the env copies are stepped (TorchRL collectors)."""

    backend: str = "local"  # local (Collector, this process) | async (AsyncCollector: one worker process collects the next batch while this one learns) | ray (RayCollector)
    num_workers: int = 1  # ray: collector actors (each steps env.num_envs / num_workers copies)
    ray_address: str | None = None  # ray: a running cluster ("auto", "ray://<head>:10001"); null: a local Ray
    ray_num_cpus: int | None = None  # ray: CPUs of the local Ray started when ray_address is null; null = all
    cpus_per_worker: float = 1.0  # ray: CPUs requested by each collector actor
    memory_per_worker: int = 2_000_000_000  # ray: bytes of memory requested by each collector actor


@dataclass
class Config:
    experiment: str = "default"  # the preset's name, recorded in summary.json
    seed: int = 0  # seeds torch, the envs and the evaluation
    resume: str | None = None  # a run directory to continue (its saved config is used); null starts a new run
    train: TrainConfig = field(default_factory=TrainConfig)
    env: EnvConfig = MISSING
    algo: Any = MISSING  # one of ALGORITHM_SCHEMAS, chosen by the algo group
    approximator: Any = MISSING  # the value function (Q, or the critic V / Q): one of APPROXIMATOR_SCHEMAS
    actor: Any = None  # the policy h(x) of the actor-critics: one of APPROXIMATOR_SCHEMAS (group actor)
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)


ALGORITHM_SCHEMAS: dict[str, type] = {
    "approx_q": ApproxQConfig,
    "actor_critic": ActorCriticConfig,
    "actor_critic_replay": ReplayActorCriticConfig,
    "fuzzy_q_iteration": FuzzyQIterationConfig,
}

APPROXIMATOR_SCHEMAS: dict[str, type[ApproximatorConfig]] = {
    "mlp": MLPConfig,
    "averaging_mlp": AveragingMLPConfig,
    "prototype_rbf": PrototypeRBFConfig,
    "rbf": RBFConfig,
    "fuzzy": FuzzyConfig,
    "cmac": CMACConfig,
    "one_hot": OneHotConfig,
}


def register_configs() -> None:
    """Store the schemas: ``base_config`` and ``schema/<group>/<name>`` (YAML options extend them
    with ``defaults: [/schema/<group>/<name>@_here_]``)."""
    store = ConfigStore.instance()
    store.store(name="base_config", node=Config)
    store.store(group="schema/env", name="env", node=EnvConfig)
    for name, schema in ALGORITHM_SCHEMAS.items():
        store.store(group="schema/algo", name=name, node=schema)
    store.store(group="schema/logger", name="logger", node=LoggerConfig)
    for name, schema in APPROXIMATOR_SCHEMAS.items():
        store.store(group="schema/approximator", name=name, node=schema)


def typed_config(loaded, source: str = "config"):
    """A saved config (``<run_dir>/config.yaml``) merged into the schemas its names select.

    Raises ConfigError naming ``source`` for an unknown algorithm or approximator or a value
    that does not fit its schema.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from rltorch.errors import ConfigError

    def schema(key: str, registry: dict, optional: bool = False):
        name = OmegaConf.select(loaded, f"{key}.name")
        if name is None and optional:
            return None
        if name not in registry:
            raise ConfigError(f"{source}: {key}.name={name!r} is unknown; available: {sorted(registry)}")
        return registry[name]()

    structured = OmegaConf.structured(
        Config(
            env=EnvConfig(),
            algo=schema("algo", ALGORITHM_SCHEMAS),
            approximator=schema("approximator", APPROXIMATOR_SCHEMAS),
            actor=schema("actor", APPROXIMATOR_SCHEMAS, optional=True),
            logger=LoggerConfig(),
        )
    )
    try:
        return OmegaConf.merge(structured, loaded)
    except OmegaConfBaseException as error:
        raise ConfigError(f"{source} does not fit the config schema: {str(error).splitlines()[0]}") from None


# --- value checks: every numeric key, in one place -----------------------------------------------
# Every int / float (and list-of-int) key of every schema must be finite and obey the rule named
# for it here (tests/test_training.py fails for a numeric key without a rule, so a key added later
# is checked the same way). A rule is (low, high, low_open, high_open); None bounds are open ends.

_AT_LEAST_1 = (1, None, False, False)
_AT_LEAST_0 = (0, None, False, False)
_AT_LEAST_2 = (2, None, False, False)
_POSITIVE = (0, None, True, False)
_UNIT = (0, 1, False, False)
_UNIT_OPEN_LOW = (0, 1, True, False)
_ANY = (None, None, False, False)

VALUE_RULES: dict[str, tuple] = {
    "num_envs": _AT_LEAST_1,
    "max_steps": _AT_LEAST_1,
    "num_actions": _AT_LEAST_2,
    "start": _UNIT,
    "end": _UNIT,
    "steps": _AT_LEAST_1,
    "gamma": _UNIT,
    "lmbda": _UNIT,
    "reward_scale": _POSITIVE,
    "lr": _POSITIVE,
    "head_lr": _POSITIVE,
    "actor_lr": _POSITIVE,
    "critic_lr": _POSITIVE,
    "batch_size": _AT_LEAST_1,
    "buffer_size": _AT_LEAST_1,
    "learning_starts": _AT_LEAST_0,
    "updates_per_step": _AT_LEAST_0,
    "frames_per_batch": _AT_LEAST_1,
    "target_period": _AT_LEAST_1,
    "tau": _UNIT_OPEN_LOW,
    "grad_clip": _POSITIVE,
    "var_beta": _UNIT,
    "var_init": _POSITIVE,
    "max_repeats": _AT_LEAST_1,
    "policy_delay": _AT_LEAST_1,
    "policy_noise": _AT_LEAST_0,
    "noise_clip": _AT_LEAST_0,
    "init_std": _AT_LEAST_0,
    "init_low": _ANY,
    "init_high": _ANY,
    "hidden": _AT_LEAST_1,
    "temperature": _POSITIVE,
    "num_prototypes": _AT_LEAST_2,
    "embedding_dim": _AT_LEAST_1,
    "top_k": _AT_LEAST_0,
    "temperature_end": _POSITIVE,
    "temperature_updates": _AT_LEAST_1,
    "trunk_updates": _AT_LEAST_0,
    "load_balance": _AT_LEAST_0,
    "num_centers": _AT_LEAST_1,
    "width": _POSITIVE,
    "num_points": _AT_LEAST_2,
    "tiles": _AT_LEAST_1,
    "tilings": _AT_LEAST_1,
    "scalars_every": _AT_LEAST_0,
    "histograms_every": _AT_LEAST_0,
    "surfaces_every": _AT_LEAST_0,
    "video_every": _AT_LEAST_0,
    "every": _AT_LEAST_0,
    "keep": _AT_LEAST_1,
    "episodes": _AT_LEAST_1,
    "total_steps": _AT_LEAST_1,
    "stop_return": _ANY,
    "stop_success_rate": _UNIT,
    "time_limit_s": _POSITIVE,
    "num_workers": _AT_LEAST_1,
    "ray_num_cpus": _AT_LEAST_1,
    "cpus_per_worker": _POSITIVE,
    "memory_per_worker": _AT_LEAST_1,
    "ratio": _UNIT,
    "action_l2": _AT_LEAST_0,
    "target_low": _ANY,
    "target_high": _ANY,
    "input_clip": _POSITIVE,
    "random_prob": _UNIT,
    "num_threads": _AT_LEAST_1,
    "seed": _AT_LEAST_0,
    "state_low": _ANY,
    "state_high": _ANY,
    "substeps": _AT_LEAST_1,
    "tol": _POSITIVE,
    "max_sweeps": _AT_LEAST_1,
}


# Every str key of every schema is either a choice, checked against its tuple in rltorch.choices,
# or free text (names of registered things are checked where they are looked up, listing them).
from rltorch import choices as _choices  # noqa: E402

CHOICE_RULES: dict[str, tuple[str, ...]] = {
    "update": _choices.UPDATES,
    "target": _choices.TARGETS,
    "trunk": _choices.TRUNK_MODES,
    "loss_function": _choices.LOSS_FUNCTIONS,
    "reduction": _choices.REDUCTIONS,
    "target_update": _choices.TARGET_UPDATES,
    "optimizer": _choices.OPTIMIZERS,
    "head_optimizer": _choices.OPTIMIZERS,
    "sampler": _choices.SAMPLERS,
    "strategy": _choices.HER_STRATEGIES,
    "actor_rule": _choices.ACTOR_RULES,
    "estimator": _choices.ESTIMATORS,
    "loss": _choices.REPLAY_LOSSES,
    "schedule": _choices.SCHEDULES,
    "activation": _choices.ACTIVATIONS,
    "output": _choices.AVERAGING_OUTPUTS,
    "init": _choices.INITS,
    "actor_squash": _choices.SQUASHES,
    "backend": _choices.COLLECTOR_BACKENDS,
    "dtype": _choices.DTYPES,
}
FREE_TEXT = ("name", "experiment", "device", "resume", "ray_address")  # checked where they are used


def _describe(rule: tuple) -> str:
    low, high, low_open, high_open = rule
    if low is None and high is None:
        return "a finite number"
    if high is None:
        return f"{'>' if low_open else '>='} {low}"
    return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def _check_value(key: str, value, rule: tuple) -> None:
    import math

    from rltorch.errors import ConfigError

    low, high, low_open, high_open = rule
    number = float(value)
    ok = math.isfinite(number)
    ok = ok and (low is None or (number > low if low_open else number >= low))
    ok = ok and (high is None or (number < high if high_open else number <= high))
    if not ok:
        raise ConfigError(f"{key} must be {_describe(rule)}, got {value!r}")


def text_fields(schema: type) -> list[str]:
    """Names of a schema's str fields (what CHOICE_RULES or FREE_TEXT must cover)."""
    import dataclasses

    return [f.name for f in dataclasses.fields(schema) if str(f.type).replace(" | None", "") == "str"]


def numeric_fields(schema: type) -> list[str]:
    """Names of a schema's int / float / list-of-int fields (what VALUE_RULES must cover)."""
    import dataclasses

    numeric = ("int", "float", "list[int]", "list[float]")
    return [
        f.name
        for f in dataclasses.fields(schema)
        if any(str(f.type).replace(" | None", "") == kind for kind in numeric)
    ]


def validate_values(cfg) -> None:
    """Checks every numeric value of a composed config against :data:`VALUE_RULES` and every choice
    against :data:`CHOICE_RULES`; the first bad one is a ConfigError naming its key and what is
    allowed (``algo.lr must be > 0, got inf``, ``algo.loss='sac' is not one of ['ddpg', 'td3']``)."""
    import dataclasses

    from omegaconf import DictConfig, OmegaConf

    from rltorch.errors import ConfigError

    def visit(node, prefix: str) -> None:
        schema = OmegaConf.get_type(node)
        if not dataclasses.is_dataclass(schema):
            return
        for name in numeric_fields(schema):
            value = node.get(name)
            if value is None:
                continue
            rule = VALUE_RULES.get(name, _ANY)
            for item in value if OmegaConf.is_list(value) else [value]:
                _check_value(f"{prefix}{name}", item, rule)
        for name in text_fields(schema):
            value = node.get(name)
            if value is not None and name in CHOICE_RULES and value not in CHOICE_RULES[name]:
                raise ConfigError(f"{prefix}{name}={value!r} is not one of {list(CHOICE_RULES[name])}")
        for name in node:
            child = node.get(name)
            if isinstance(child, DictConfig):
                visit(child, f"{prefix}{name}.")

    visit(cfg, "")
