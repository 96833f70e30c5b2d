"""Typed configs of the training app: every key is declared (and documented) once, here.

``register_configs()`` stores the schemas in Hydra's ConfigStore; the YAML files under ``conf/``
extend them (``defaults: [/schema/<group>/<name>@_here_]``), so an unknown key, a wrong type or a missing value
fails at composition with Hydra's one-line error naming the key. ``train()`` accepts any
OmegaConf node of this shape (a composed Hydra config or ``OmegaConf.structured(Config)``).

Groups: ``env``, ``algo``, ``approximator`` (one schema per kind, so ``approximator=rbf`` only
accepts RBF keys), ``logger``, and ``experiment`` presets (``# @package _global_`` files).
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
class ApproxQConfig:
    """Approximate Q-learning with experience replay (deck 000 slides 36-45)."""

    name: str = "approx_q"  # the algorithm; approx_q is the only one for now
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
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)


@dataclass
class ApproximatorConfig:
    name: str = MISSING  # mlp | averaging_mlp | rbf | fuzzy | cmac | one_hot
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
class RBFConfig(ApproximatorConfig):
    """Gaussian RBFs on a grid over the physical state (angle periodic), deck 000 slide 38."""

    name: str = "rbf"
    num_centers: list[int] = field(default_factory=lambda: [11, 11])  # centres per state dimension
    width: float | None = None  # RBF width in state units; null = the grid spacing per dimension
    normalized: bool = True  # divide by the sum of the RBFs


@dataclass
class FuzzyConfig(ApproximatorConfig):
    """Triangular fuzzy partition on the physical state, deck 000 slide 38."""

    name: str = "fuzzy"
    num_points: list[int] = field(default_factory=lambda: [15, 15])  # cores per state dimension


@dataclass
class CMACConfig(ApproximatorConfig):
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


@dataclass
class TrainConfig:
    total_steps: int = 30_000  # env steps (over all copies) of the run
    stop_return: float | None = None  # stop early once an evaluation's mean return reaches this; null = never
    num_threads: int = 1  # torch intra-op threads (small nets on a shared CPU: 1 is fastest)
    device: str = "cpu"  # torch device of the networks and the collector


@dataclass
class Config:
    experiment: str = "default"  # the preset's name, recorded in summary.json
    seed: int = 0  # seeds torch, the envs and the evaluation
    resume: str | None = None  # a run directory to continue (its saved config is used); null starts a new run
    train: TrainConfig = field(default_factory=TrainConfig)
    env: EnvConfig = MISSING
    algo: ApproxQConfig = MISSING
    approximator: Any = MISSING  # one of APPROXIMATOR_SCHEMAS, chosen by the approximator group
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


APPROXIMATOR_SCHEMAS: dict[str, type[ApproximatorConfig]] = {
    "mlp": MLPConfig,
    "averaging_mlp": AveragingMLPConfig,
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
    store.store(group="schema/algo", name="approx_q", node=ApproxQConfig)
    store.store(group="schema/logger", name="logger", node=LoggerConfig)
    for name, schema in APPROXIMATOR_SCHEMAS.items():
        store.store(group="schema/approximator", name=name, node=schema)
