"""Typed configs of the training app: every key is declared (and documented) once, on its field.

``register_configs()`` stores the schemas in Hydra's ConfigStore; the YAML files under ``rltorch/conf/``
extend them (``defaults: [/schema/<group>/<name>@_here_]``), so an unknown key, a wrong type or a missing value
fails at composition with Hydra's one-line error naming the key. ``train()`` accepts any
OmegaConf node of this shape (a composed Hydra config or ``OmegaConf.structured(Config)``).

Groups: ``env``, ``algo`` (one schema per algorithm, from the registry in
:mod:`rltorch.algorithms.schemas`, so ``algo=actor_critic`` only accepts the actor-critic's keys),
``approximator`` (the value function; one schema per kind, so ``approximator=rbf`` only accepts RBF
keys), ``actor`` (the actor-critics' policy, the same schemas), ``logger``, and ``experiment``
presets (``# @package _global_`` files). Each key's range or choices sit on its field
(:func:`rltorch.settings.setting`); :func:`validate_values` checks a composed config against them.

This module imports no torch: ``--help``, ``--cfg job`` and composition errors answer at once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from rltorch import choices
from rltorch.algorithms.schemas import ALGORITHMS
from rltorch.settings import (
    ANY,
    AT_LEAST_0,
    AT_LEAST_1,
    AT_LEAST_2,
    POSITIVE,
    UNIT,
    field_rule,
    nested_schemas,
    numeric_fields,
    setting,
    text_fields,
)


@dataclass
class EnvConfig:
    name: str = setting(
        "pendulum", free_text=True
    )  # a registered env: rltorch.envs.ENVIRONMENTS (pendulum, gym_pendulum, ...)
    num_envs: int = setting(
        16, AT_LEAST_1
    )  # copies stepped together (batch_size of a torch env, num_envs of a gym one)
    max_steps: int | None = setting(
        None, AT_LEAST_1
    )  # episode length (truncation); null keeps the env's default
    num_actions: int = setting(
        5, AT_LEAST_2
    )  # discrete actions per action dimension (grid incl. the bounds, slide 37)
    kwargs: dict[str, Any] = field(default_factory=dict)  # extra env constructor arguments


@dataclass
class ApproximatorConfig:
    name: str = setting(
        MISSING, free_text=True
    )  # mlp | averaging_mlp | prototype_rbf | rbf | fuzzy | cmac | one_hot
    init: str = setting("zeros", choices=choices.INITS)  # head theta init: zeros | uniform | normal
    init_std: float = setting(0.01, AT_LEAST_0)  # std of init=normal
    init_low: float = setting(0.0, ANY)  # bounds of init=uniform
    init_high: float = setting(0.0, ANY)


@dataclass
class MLPConfig(ApproximatorConfig):
    """Q(x) = phi(x; w)^T theta with an MLP trunk reading the observation scaled to [-1, 1]."""

    name: str = "mlp"
    hidden: list[int] = setting(
        range=AT_LEAST_1, factory=lambda: [64, 64]
    )  # trunk layer sizes (the last = features N)
    activation: str = setting("relu", choices=choices.ACTIVATIONS)  # relu | tanh | elu | softplus
    init: str = "normal"
    init_std: float = 0.1


@dataclass
class AveragingMLPConfig(MLPConfig):
    """An MLP trunk whose output weights are nonnegative and sum to one (averaging network)."""

    name: str = "averaging_mlp"
    output: str = setting("softmax", choices=choices.AVERAGING_OUTPUTS)  # softmax | normalized_relu
    temperature: float = setting(1.0, POSITIVE)  # softmax temperature
    init: str = "zeros"


@dataclass
class PrototypeRBFConfig(MLPConfig):
    """A normalised RBF network on a learned embedding (averaging network with local prototypes):
    w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2 T)), trainable centres c_i and widths s_i."""

    name: str = "prototype_rbf"
    hidden: list[int] = field(
        default_factory=lambda: [64]
    )  # embedding MLP layers; [] = the scaled input itself
    num_prototypes: int = setting(256, AT_LEAST_2)  # prototypes N (>= 2): the head has N x M entries
    embedding_dim: int = setting(
        2, AT_LEAST_1
    )  # size of the embedding e(x) the centres live in (ignored for hidden=[])
    width: float = setting(0.1, POSITIVE)  # initial RBF width s_i in embedding units (trainable)
    temperature: float = setting(1.0, POSITIVE)  # T > 0 divides the logits; T -> 0 makes w one-hot (tabular)
    top_k: int = setting(0, AT_LEAST_0)  # keep the k largest weights, renormalised; 0 keeps all
    temperature_end: float | None = setting(
        None, POSITIVE
    )  # T reached after temperature_updates (geometric); null: T
    temperature_updates: int = setting(10_000, AT_LEAST_1)  # updates over which T moves to temperature_end
    trunk_updates: int = setting(
        0, AT_LEAST_0
    )  # updates the trunk trains for, then stays fixed; 0: always trains
    bounded: bool = False  # e(x) = tanh(MLP(x)) in [-1, 1]^d, where the centres start (hidden=[]: no-op)
    load_balance: float = setting(
        0.0, AT_LEAST_0
    )  # lambda >= 0: + lambda (N sum_i wbar_i^2 - 1), wbar the batch-mean w
    init: str = "zeros"


@dataclass
class GridConfig(ApproximatorConfig):
    """Grid approximators on the physical state: the box they cover (default: the env's state box)."""

    state_low: list[float] | None = setting(
        None, ANY
    )  # low corner of the grid per state dimension; null = the env's
    state_high: list[float] | None = setting(None, ANY)  # high corner (states outside are clamped to the box)


@dataclass
class RBFConfig(GridConfig):
    """Gaussian RBFs on a grid over the physical state (angle periodic), deck 000 slide 38."""

    name: str = "rbf"
    num_centers: list[int] = setting(
        range=AT_LEAST_1, factory=lambda: [11, 11]
    )  # centres per state dimension
    width: float | None = setting(
        None, POSITIVE
    )  # RBF width in state units; null = the grid spacing per dimension
    normalized: bool = True  # divide by the sum of the RBFs


@dataclass
class FuzzyConfig(GridConfig):
    """Triangular fuzzy partition on the physical state, deck 000 slide 38."""

    name: str = "fuzzy"
    num_points: list[int] = setting(range=AT_LEAST_2, factory=lambda: [15, 15])  # cores per state dimension
    core_power: list[float] = setting(
        range=POSITIVE, factory=lambda: [1.0]
    )  # per dimension (or one for all): cores at mid + half sign(u) |u|^p, u even in [-1, 1]; 1 = even grid, > 1 packs them near the box's middle


@dataclass
class CMACConfig(GridConfig):
    """CMAC / tile coding on the physical state, deck 001."""

    name: str = "cmac"
    tiles: list[int] = setting(
        range=AT_LEAST_1, factory=lambda: [10, 10]
    )  # tiles per dimension in each tiling
    tilings: int = setting(8, AT_LEAST_1)  # shifted tilings


@dataclass
class OneHotConfig(ApproximatorConfig):
    """The tabular representation of a finite env (reads the state index)."""

    name: str = "one_hot"


@dataclass
class ModelConfig:
    """A model of the system, deck 000 slide 57 (:mod:`rltorch.models.dyna`): ``mlp_ensemble``, K
    MLPs learned from the run's transitions, ``local_linear`` (:class:`LocalLinearModelConfig`), or
    ``exact``, the env's own dynamics; a share of every replayed minibatch is imagined from it (Dyna),
    and ``algo.actor_gradient=model`` moves the actor through it (SVG(1))."""

    name: str = setting("mlp_ensemble", choices=choices.MODELS)  # mlp_ensemble | exact
    ensemble: int = setting(5, AT_LEAST_1)  # members of the learned ensemble
    hidden: list[int] = setting(range=AT_LEAST_1, factory=lambda: [200, 200])  # hidden layers of each member
    lr: float = setting(1e-3, POSITIVE)  # Adam step size of the model
    train_every: int = setting(1, AT_LEAST_1)  # learner updates per model step (each on the real minibatch)
    dyna_ratio: float = setting(0.5, UNIT)  # share of each minibatch replaced by imagined transitions
    horizon: int = setting(1, AT_LEAST_1)  # steps of each imagined rollout from a replayed observation


@dataclass
class LocalLinearModelConfig(ModelConfig):
    """``local_linear``: local linear models z' - z = A_i z + B_i u + c_i (local quadratic rewards) blended
    by normalised RBFs over the env's state box, fitted by ridge least squares over every transition of
    the run (:class:`rltorch.models.dynamics.LocalLinearDynamics`); the ensemble's keys are unused."""

    name: str = "local_linear"
    num_centers: int = setting(7, AT_LEAST_1)  # RBF centres per state dimension (7 x 7 = 49 local models)
    width: float | None = setting(None, POSITIVE)  # RBF width in state units; null = the grid spacing
    ridge: float = setting(1e-3, POSITIVE)  # lambda of (Phi^T Phi + lambda I)^-1 Phi^T Y
    refit_every: int = setting(256, AT_LEAST_1)  # transitions added between least-squares solves


@dataclass
class LoggerConfig:
    tensorboard: bool = True  # write TensorBoard event files into <run_dir>/tensorboard
    scalars_every: int = setting(
        1_000, AT_LEAST_0
    )  # env steps between scalar logs (losses, TD error, Q, norms, rates)
    histograms_every: int = setting(10_000, AT_LEAST_0)  # env steps between parameter histograms; 0 disables
    surfaces_every: int = setting(
        10_000, AT_LEAST_0
    )  # env steps between value / policy surface images; 0 disables
    video: bool = True  # video of one evaluation episode at the end (envs with a renderer)
    video_every: int = setting(
        0, AT_LEAST_0
    )  # env steps between evaluation videos during training; 0 = only at the end
    progress: bool | None = None  # progress bar; null = only when stdout is a terminal
    tracker: str = setting(
        "none", choices=choices.TRACKERS
    )  # an experiment tracker beside TensorBoard, the same tags at the same steps: none | csv (<run_dir>/csv) | mlflow | wandb
    tracker_project: str = setting(
        "rltorch", free_text=True
    )  # the MLflow experiment / W&B project runs log into
    mlflow_tracking_uri: str | None = setting(
        None, free_text=True
    )  # MLflow's store (sqlite:///mlflow.db, http://host:5000); null: MLFLOW_TRACKING_URI or MLflow's default
    wandb_mode: str = setting(
        "offline", choices=choices.WANDB_MODES
    )  # offline: <run_dir>/wandb, uploaded later with `wandb sync`; online: the W&B server


@dataclass
class CheckpointConfig:
    every: int = setting(
        10_000, AT_LEAST_0
    )  # env steps between checkpoints (one is always written at the end)
    keep: int = setting(2, AT_LEAST_1)  # newest checkpoints kept on disk


@dataclass
class EvalConfig:
    every: int = setting(2_000, AT_LEAST_0)  # env steps between greedy evaluations; 0 = only at the end
    episodes: int = setting(
        16, AT_LEAST_1
    )  # episodes per evaluation, run in parallel on a batched copy of the env
    seed: int = setting(
        12_345, AT_LEAST_0
    )  # seed of the evaluation env (the same start states at every evaluation)
    # constructor arguments of the evaluation env over env.kwargs (e.g. its start distribution)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    keep_best: bool = False  # save the best-evaluated policy (success, then return): checkpoints/best.pt
    max_steps: int | None = setting(
        None, AT_LEAST_1
    )  # steps of each evaluation episode (the evaluation env truncates there); null: the env's episode length
    success: str = setting(
        "last", choices=choices.EVAL_SUCCESS
    )  # an episode's success (envs with is_success): last (at its last step) | held (at every step from eval.success_from to its end)
    success_from: int = setting(
        0, AT_LEAST_0
    )  # held: the step (the state after that many) from which the state must stay in the success set; <= the episode's steps


@dataclass
class JudgeConfig:
    """The run's policy judged at its end on starts / goals that neither its training nor its
    stopping rule saw (:func:`rltorch.training.judge.judge_policy`), into summary.json's ``judged``."""

    episodes: int = setting(0, AT_LEAST_0)  # judged episodes (unseen starts or goals); 0: no judging
    seed: int = setting(50_000, AT_LEAST_0)  # seed of the judged env; must differ from eval.seed
    best: bool = False  # judge checkpoints/best.pt (eval.keep_best) instead of the final policy


@dataclass
class TrainConfig:
    total_steps: int = setting(30_000, AT_LEAST_1)  # env steps (over all copies) of the run
    stop_return: float | None = setting(
        None, ANY
    )  # stop early once an evaluation's mean return reaches this; null = never
    stop_success_rate: float | None = setting(
        None, UNIT
    )  # stop once an evaluation's success rate reaches this (goal envs)
    time_limit_s: float | None = setting(
        None, POSITIVE
    )  # stop once the run's wall time (all segments) reaches this; null: none
    train_time_limit_s: float | None = setting(
        None, POSITIVE
    )  # stop once the run's training time (wall time less evaluations, all segments) reaches this; null: none
    num_threads: int = setting(
        1, AT_LEAST_1
    )  # torch intra-op threads (small nets on a shared CPU: 1 is fastest)
    device: str = setting(
        "cpu", free_text=True
    )  # torch device of the networks and the collector (checked against torch)
    precision: str = setting(
        "fp32", choices=choices.PRECISIONS
    )  # fp32 | bf16: the updates' matrix products in bfloat16 (torch.autocast; weights, optimizer states, acting and evaluation stay float32); network learners only
    optimizer_kernels: str = setting(
        "foreach", choices=choices.OPTIMIZER_KERNELS
    )  # foreach (bit-identical to the per-parameter loop) | fused (one kernel per step: 3.3x faster Adam on a 64 x 64 MLP, equal to round-off)


@dataclass
class CollectorConfig:
    """Where the env copies are stepped (TorchRL collectors)."""

    backend: str = setting(
        "local", choices=choices.COLLECTOR_BACKENDS
    )  # local (Collector, this process) | async (AsyncCollector: one worker process collects the next batch while this one learns) | ray (RayCollector)
    num_workers: int = setting(
        1, AT_LEAST_1
    )  # ray: collector actors (each steps env.num_envs / num_workers copies)
    ray_address: str | None = setting(
        None, free_text=True
    )  # ray: a running cluster ("auto", "ray://<head>:10001"); null: a local Ray
    ray_num_cpus: int | None = setting(
        None, AT_LEAST_1
    )  # ray: CPUs of the local Ray started when ray_address is null; null = all
    cpus_per_worker: float = setting(1.0, POSITIVE)  # ray: CPUs requested by each collector actor
    memory_per_worker: int = setting(
        2_000_000_000, AT_LEAST_1
    )  # ray: bytes of memory requested by each collector actor


@dataclass
class Config:
    experiment: str = setting("default", free_text=True)  # the preset's name, recorded in summary.json
    seed: int = setting(0, AT_LEAST_0)  # seeds torch, the envs and the evaluation
    resume: str | None = setting(
        None, free_text=True
    )  # a run directory to continue (its saved config is used); null starts a new run
    train: TrainConfig = field(default_factory=TrainConfig)
    env: EnvConfig = MISSING
    algo: Any = MISSING  # one of the registered algorithms' schemas (rltorch.algorithms.schemas), chosen by the algo group
    approximator: Any = MISSING  # the value function (Q, or the critic V / Q): one of APPROXIMATOR_SCHEMAS
    actor: Any = None  # the policy h(x) of the actor-critics: one of APPROXIMATOR_SCHEMAS (group actor)
    model: Any = None  # a model of the system (group model: mlp_ensemble | local_linear | exact); null: none
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    judge: JudgeConfig = field(default_factory=JudgeConfig)
    objective: str | None = setting(
        None, choices=choices.OBJECTIVES
    )  # what rltorch-train returns (Hydra's sweepers, e.g. Optuna, maximize it): a summary.json value; null: the summary


APPROXIMATOR_SCHEMAS: dict[str, type[ApproximatorConfig]] = {
    "mlp": MLPConfig,
    "averaging_mlp": AveragingMLPConfig,
    "prototype_rbf": PrototypeRBFConfig,
    "rbf": RBFConfig,
    "fuzzy": FuzzyConfig,
    "cmac": CMACConfig,
    "one_hot": OneHotConfig,
}


def algorithm_schemas() -> dict[str, type]:
    """name -> schema of every registered algorithm (a view of the registry, not a second table)."""
    return {name: entry.schema for name, entry in ALGORITHMS.items()}


_STORED: dict = {}  # the schemas register_configs stored last, and the store's repository then


def register_configs() -> None:
    """Store the schemas: ``base_config`` and ``schema/<group>/<name>`` (YAML options extend them
    with ``defaults: [/schema/<group>/<name>@_here_]``).

    Hydra deep-copies its config repository once per composition and per config-group listing,
    the ConfigStore singleton with it (every schema node: a third of a composition's time, and of
    ``--help``, which lists the groups 120 times). The store is read-only there (each load
    deep-copies the node it returns), so the singleton is its own deep copy.

    Storing converts every schema to an OmegaConf node (0.1 s, two thirds of a composition), so
    a second call stores again only when the schemas differ from the ones stored (an algorithm
    registered since, or a store that lost them)."""
    store = ConfigStore.instance()
    store.__deepcopy__ = lambda memo: store
    stored = (
        tuple((name, entry.schema) for name, entry in ALGORITHMS.items()),
        tuple(APPROXIMATOR_SCHEMAS.items()),
    )
    if (
        _STORED.get("schemas") == stored
        and _STORED.get("repo") is store.repo
        and "base_config.yaml" in store.repo
    ):
        return
    store.store(name="base_config", node=Config)
    store.store(group="schema/env", name="env", node=EnvConfig)
    for name, entry in ALGORITHMS.items():
        store.store(group="schema/algo", name=name, node=entry.schema)
    store.store(group="schema/logger", name="logger", node=LoggerConfig)
    store.store(group="schema/model", name="model", node=ModelConfig)
    store.store(group="schema/model", name="local_linear", node=LocalLinearModelConfig)
    for name, schema in APPROXIMATOR_SCHEMAS.items():
        store.store(group="schema/approximator", name=name, node=schema)
    _STORED.update(schemas=stored, repo=store.repo)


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
            algo=schema("algo", algorithm_schemas()),
            approximator=schema("approximator", APPROXIMATOR_SCHEMAS),
            actor=schema("actor", APPROXIMATOR_SCHEMAS, optional=True),
            logger=LoggerConfig(),
        )
    )
    try:
        return OmegaConf.merge(structured, loaded)
    except OmegaConfBaseException as error:
        raise ConfigError(f"{source} does not fit the config schema: {str(error).splitlines()[0]}") from None


def schema_tree() -> list[type]:
    """Every schema of the app (nested ones included): what the rules test walks."""
    roots = [
        Config,
        EnvConfig,
        LoggerConfig,
        ModelConfig,
        LocalLinearModelConfig,
        *algorithm_schemas().values(),
        *APPROXIMATOR_SCHEMAS.values(),
    ]
    seen: list[type] = []
    while roots:
        schema = roots.pop()
        if schema not in seen:
            seen.append(schema)
            roots.extend(nested_schemas(schema).values())
    return seen


def validate_values(cfg) -> None:
    """Checks every numeric value and every choice of a composed config against the rule on its
    field; the first bad one is a ConfigError naming its key and what is allowed
    (``algo.lr must be > 0, got inf``, ``algo.loss='sac' is not one of ['ddpg', 'td3']``)."""
    from omegaconf import DictConfig, OmegaConf

    def visit(node, prefix: str) -> None:
        schema = OmegaConf.get_type(node)
        if not dataclasses.is_dataclass(schema):
            return
        for name in (*numeric_fields(schema), *text_fields(schema)):
            rule = field_rule(schema, name)
            value = node.get(name)
            if rule is not None and value is not None:
                rule.check(f"{prefix}{name}", list(value) if OmegaConf.is_list(value) else value)
        for name in node:
            child = node.get(name)
            if isinstance(child, DictConfig):
                visit(child, f"{prefix}{name}.")

    visit(cfg, "")
