"""The algorithm registry and every algorithm's typed config, torch-free.

One entry per algorithm: ``@algorithm(name, "module:Class")`` on its schema. The registry
(:data:`ALGORITHMS`) is the only list of algorithms: Hydra's config store (``schema/algo/<name>``,
extended by ``rltorch/conf/algo/<name>.yaml``), the saved-config loader and ``algorithm_class`` all read it,
and the class module is imported only when a run builds it. Every key declares its range or
choices (and whether it shapes the saved state) on its own field (:func:`rltorch.settings.setting`);
the keys algorithms share are declared once, in :class:`AlgorithmConfig`, :class:`LearnerConfig`,
:class:`ReplayConfig` and :class:`ActorReplayConfig`.

Adding an algorithm: its module (a :class:`~rltorch.algorithms.base.Algorithm`), its schema here,
and ``rltorch/conf/algo/<name>.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rltorch import choices
from rltorch.settings import (
    ANY,
    AT_LEAST_0,
    AT_LEAST_1,
    MISSING,
    POSITIVE,
    UNIT,
    UNIT_OPEN_LOW,
    setting,
)


@dataclass(frozen=True)
class AlgorithmEntry:
    name: str
    schema: type
    target: str  # "module:Class", imported on first use


ALGORITHMS: dict[str, AlgorithmEntry] = {}


def algorithm(name: str, target: str):
    """Registers the decorated schema as the config of algorithm ``name``, built by ``target``."""

    def register(schema: type) -> type:
        ALGORITHMS[name] = AlgorithmEntry(name, schema, target)
        return schema

    return register


# --- parts of several schemas ---------------------------------------------------------------------
@dataclass
class ExplorationConfig:
    schedule: str = setting(
        "linear", choices=choices.SCHEDULES
    )  # constant | linear | exponential | glie (formulas: rltorch.exploration)
    start: float = setting(1.0, UNIT)  # eps_0
    end: float = setting(
        0.05, UNIT
    )  # the final eps of linear and the floor of exponential (glie has no floor)
    steps: int = setting(
        3_000, AT_LEAST_1
    )  # env steps S: linear reaches `end` at S, exponential at S; glie eps_0 / (1 + k / S)


@dataclass
class SigmaConfig(ExplorationConfig):
    """The Gaussian exploration std sigma_k (slide 50), as a fraction of the action half-range
    (high - low) / 2, following the same schedules as epsilon."""

    schedule: str = "constant"
    start: float = 0.3
    end: float = 0.05
    steps: int = 100_000
    random_prob: float = setting(
        0.0, UNIT
    )  # probability of a uniformly random action instead (HER baselines' random_eps 0.3)


@dataclass
class HERConfig:
    """Hindsight experience replay (Andrychowicz et al. 2017) for goal-conditioned envs (Fetch)."""

    enabled: bool = setting(
        False, state=True
    )  # relabel sampled goals (needs an env with desired_goal / achieved_goal)
    strategy: str = setting(
        "future", choices=choices.HER_STRATEGIES
    )  # future (a later achieved goal of the episode) | final | episode | random
    ratio: float = setting(
        0.8, UNIT
    )  # share of each minibatch relabelled: 0.8 = 4 relabelled goals per real one


@dataclass
class LearningRateScheduleConfig:
    """Every learning rate of the learner's optimizers times f(k / S) at env step k
    (:class:`rltorch.algorithms.optim.LearningRateSchedule`); ``constant`` leaves them as set."""

    schedule: str = setting(
        "constant", choices=choices.LR_SCHEDULES
    )  # constant | linear: 1 + (end - 1) min(k / S, 1) | cosine: end + (1 - end) (1 + cos(pi min(k / S, 1))) / 2
    end: float = setting(0.0, UNIT)  # f at S and after: the final rate as a fraction of the configured one
    steps: int | None = setting(None, AT_LEAST_1)  # S in env steps; null = train.total_steps


# --- the bases ------------------------------------------------------------------------------------
@dataclass
class AlgorithmConfig:
    """Keys of every algorithm."""

    name: str = setting(MISSING, free_text=True)  # the algorithm (one of ALGORITHMS)
    gamma: float = setting(0.98, UNIT)  # discount factor
    reward_scale: float = setting(
        0.1, POSITIVE
    )  # learn on r * reward_scale (values in scaled units; greedy policy unchanged)


@dataclass
class LearnerConfig(AlgorithmConfig):
    """Keys of every algorithm that learns from env steps (the planners have none of them)."""

    frames_per_batch: int = setting(
        16, AT_LEAST_1
    )  # env steps per collector batch (over all copies) between update rounds
    learning_starts: int = setting(
        0, AT_LEAST_0
    )  # env steps of uniformly random actions before the first update
    grad_clip: float | None = setting(
        10.0, POSITIVE
    )  # max global gradient norm (per network); null disables clipping
    input_norm: bool = setting(
        False, state=True
    )  # networks read (x - mean) / std of all inputs seen, clipped to +-input_clip
    input_clip: float = setting(5.0, POSITIVE)  # clip of the normalised inputs (HER baselines: 5)
    lr_schedule: LearningRateScheduleConfig = field(default_factory=LearningRateScheduleConfig)


@dataclass
class ReplayConfig(LearnerConfig):
    """Keys of the learners that update from a replay buffer (deck 000 slide 44), HER included."""

    batch_size: int = setting(256, AT_LEAST_1)  # transitions per update
    buffer_size: int = setting(
        100_000, AT_LEAST_1, state=True
    )  # replay buffer capacity (transitions; oldest overwritten)
    sampler: str = setting(
        "uniform", choices=choices.SAMPLERS
    )  # uniform (RandomSampler); prioritized is unavailable on this torchrl build
    learning_starts: int = 1_000
    updates_per_step: float = setting(
        0.25, AT_LEAST_0
    )  # gradient updates per env step (fractions accumulate across batches)
    tau: float = setting(
        0.005, UNIT_OPEN_LOW
    )  # Polyak factor: theta_target <- (1 - tau) theta_target + tau theta
    her: HERConfig = field(default_factory=HERConfig)


@dataclass
class ActorReplayConfig(ReplayConfig):
    """Keys of the replay learners with an actor moved along dQ/du (actor_critic_replay, sac)."""

    actor_gradient: str = setting(
        "critic", choices=choices.ACTOR_GRADIENTS
    )  # dQ/du of the actor step: critic (Q(x, u)) | model (SVG(1): r + gamma V(f(x, u)) through model=)


# --- the algorithms -------------------------------------------------------------------------------
@algorithm("approx_q", "rltorch.algorithms.approx_q:ApproxQ")
@dataclass
class ApproxQConfig(ReplayConfig):
    """Approximate Q-learning with experience replay (deck 000 slides 36-45)."""

    name: str = "approx_q"
    update: str = setting(
        "standard", choices=choices.UPDATES, state=True
    )  # standard (gradient rule, slide 41) | averaging (deck 001, normalized phi)
    target: str = setting(
        "q_learning", choices=choices.TARGETS, state=True
    )  # q_learning (max_u') | sarsa (u' ~ behaviour policy) | expected_sarsa
    lr: float = setting(2e-3, POSITIVE)  # learning rate alpha
    optimizer: str = setting("adam", choices=choices.OPTIMIZERS, state=True)  # adam | sgd
    head_optimizer: str | None = setting(
        None, choices=choices.OPTIMIZERS, state=True
    )  # optimizer of the head theta: adam | sgd; null = algo.optimizer
    head_lr: float | None = setting(
        None, POSITIVE
    )  # learning rate of the head theta; null = algo.lr (trunk keeps algo.lr)
    frames_per_batch: int = 128
    target_update: str = setting(
        "soft", choices=choices.TARGET_UPDATES, state=True
    )  # hard (copy every target_period updates) | soft (Polyak, tau) | none
    target_period: int = setting(500, AT_LEAST_1)  # updates between hard target copies
    tau: float = 0.01
    double_q: bool = setting(
        False, state=True
    )  # double Q-learning: argmax by the online net, value by the target net
    reduction: str = setting(
        "mean", choices=choices.REDUCTIONS, state=True
    )  # mean | sum (sum + sgd: per-sample lr * w_i (y - theta)) | per_parameter (averaging: each head entry steps toward the w-weighted mean of its batch targets)
    loss_function: str = setting(
        "l2", choices=choices.LOSS_FUNCTIONS
    )  # l2 (the deck's rule) | smooth_l1 (Huber, standard update only)
    trunk: str = setting(
        "standard", choices=choices.TRUNK_MODES, state=True
    )  # learned trunk under update=averaging: frozen | averaging | standard
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)


@algorithm("actor_critic", "rltorch.algorithms.actor_critic:ActorCritic")
@dataclass
class ActorCriticConfig(LearnerConfig):
    """Deck 000's Gaussian-exploration actor-critic, online (slides 47-52).

    u_k = clip(h(x_k) + N(0, sigma_k^2)); Delta_k = r_{k+1} + gamma V(x_{k+1}) - V(x_k) (zero
    bootstrap at termination only); critic theta <- theta + alpha_critic Delta_k dV/dtheta (or the
    averaging rule); actor vartheta <- vartheta + alpha_actor [u_k - h(x_k)] w_k dh/dvartheta with
    w_k = Delta_k (deck), [Delta_k > 0] (CACLA) or repeated ceil(Delta_k / sqrt(var_k)) times
    (CACLA+Var). One update per collector batch, on all env copies at once (env.num_envs = 1
    and frames_per_batch = 1 is the lecture's algorithm exactly). The critic approximator is the
    ``approximator`` group, the actor's the ``actor`` group.
    """

    name: str = "actor_critic"
    actor_rule: str = setting(
        "deck", choices=choices.ACTOR_RULES, state=True
    )  # deck (w = Delta, slide 51) | cacla (w = [Delta > 0]) | cacla_var (repeat ceil(Delta / sqrt(var)) times)
    update: str = setting(
        "standard", choices=choices.UPDATES, state=True
    )  # the critic's rule: standard (gradient, slide 49) | averaging (deck 001; normalized features)
    estimator: str = setting(
        "td0", choices=choices.ESTIMATORS, state=True
    )  # td0 (slide 52) | td_lambda (TorchRL's TD(lambda) over each copy's frames_per_batch / num_envs steps)
    lmbda: float = setting(0.9, UNIT)  # lambda of estimator=td_lambda
    critic_lr: float = setting(
        1e-3, POSITIVE
    )  # alpha_critic (slide 52: actor and critic have their own rates)
    actor_lr: float = setting(1e-3, POSITIVE)  # alpha_actor
    optimizer: str = setting(
        "adam", choices=choices.OPTIMIZERS, state=True
    )  # adam | sgd (sgd is the deck's plain gradient step)
    critic_optimizer: str | None = setting(
        None, choices=choices.OPTIMIZERS, state=True
    )  # the critic's own: adam | sgd; null = algo.optimizer (update=averaging with sgd and critic_lr <= 1 keeps max|theta| within max(max|theta_0|, r_max / (1 - gamma)))
    actor_squash: str = setting(
        "clip", choices=choices.SQUASHES, state=True
    )  # clip (h = phi^T vartheta, clipped when acting) | tanh (h = mid + half tanh(phi^T vartheta))
    actor_odd: bool = setting(
        False, state=True
    )  # h(-x) = -h(x) by construction, h = (g(x) - g(-x)) / 2: for plants symmetric under (x, u) -> (-x, -u) (cart-pole, pendulums); needs symmetric action bounds
    var_beta: float = setting(0.001, UNIT)  # CACLA+Var: var <- (1 - beta) var + beta Delta^2
    var_init: float = setting(1.0, POSITIVE)  # CACLA+Var: var_0
    max_repeats: int = setting(20, AT_LEAST_1)  # CACLA+Var: cap on ceil(Delta / sqrt(var)) per update
    actor_gradient: str = setting(
        "critic", choices=choices.ACTOR_GRADIENTS
    )  # critic (the actor rule on the critic's TD error) | model (SVG(1): the actor climbs s r + gamma V(f(x, h(x))) through model=, with model.dyna_ratio=0)
    exploration: SigmaConfig = field(default_factory=SigmaConfig)


@dataclass
class GaussianPolicyConfig(ExplorationConfig):
    """The std sigma_k of the natural actor-critic's Gaussian policy N(h(x), sigma_k^2), as a fraction
    of the action half-range: the score psi divides by sigma^2, so it stays > 0 (no random actions)."""

    schedule: str = "constant"
    start: float = setting(0.1, UNIT_OPEN_LOW)
    end: float = setting(0.05, UNIT_OPEN_LOW)
    steps: int = 100_000


@algorithm("nac", "rltorch.algorithms.nac:NaturalActorCritic")
@dataclass
class NaturalActorCriticConfig(LearnerConfig):
    """The incremental natural actor-critic (Bhatnagar, Sutton, Ghavamzadeh & Lee 2009, Algorithm 3),
    online, or Peters & Schaal's (2008) episodic and LSTD-Q forms (``natural_gradient``); deck 000 slide
    57's "natural policy gradient" with "compatible BFs for the critic".

    Delta_k = r_{k+1} + gamma V(x_{k+1}) - V(x_k); V(x; theta) <- theta + alpha_critic Delta_k dV/dtheta;
    advantage A_w(x, u) = psi(x, u)^T w with psi = grad_vartheta log pi(u|x) = (u - h(x)) / sigma^2 dh/dvartheta,
    w <- w + beta (Delta_k - A_w) psi; actor vartheta <- vartheta + alpha_actor w (w is the natural gradient
    F^-1 grad J, Kakade 2002). ``critic_features=plain``: A_w = phi([x, u])^T w on the ``approximator``
    group's features of [x, u], the actor along (F_k + ridge I)^-1 mean psi A_w with F_k a running
    mean of psi psi^T. ``natural_gradient=episodic``: (w, J) from the least squares R_i - b(x_0^i) =
    (sum_t gamma^t psi_t)^T w + J over ``episodes_per_update`` whole episodes, then one actor step
    vartheta += alpha_actor w. ``natural_gradient=lstd``: (v, w) from LSTD-Q(lambda) on the features
    (phi(x), psi(x, u)), V's weights set to v, an actor step when w turned by at most
    ``angle_tolerance`` degrees since the previous batch. The critic V is the ``approximator`` group,
    the actor h the ``actor`` group.
    """

    name: str = "nac"
    grad_clip: float | None = None
    critic_features: str = setting(
        "compatible", choices=choices.ADVANTAGE_FEATURES, state=True
    )  # compatible (A_w = psi^T w) | plain (A_w = phi([x, u])^T w, non-compatible)
    update: str = setting(
        "standard", choices=choices.UPDATES, state=True
    )  # the rule of V: standard (gradient, slide 49) | averaging (deck 001; normalized features)
    estimator: str = setting(
        "td0", choices=choices.ESTIMATORS, state=True
    )  # Delta from td0 | td_lambda (over each copy's frames_per_batch / num_envs steps)
    lmbda: float = setting(0.9, UNIT)  # lambda of estimator=td_lambda
    critic_lr: float = setting(0.1, POSITIVE)  # alpha_critic: step of V
    advantage_lr: float = setting(0.01, POSITIVE)  # beta: step of w (plain SGD, as in the paper)
    actor_lr: float = setting(0.01, POSITIVE)  # alpha_actor: vartheta += alpha_actor w (slower than beta)
    optimizer: str = setting(
        "sgd", choices=choices.OPTIMIZERS, state=True
    )  # optimizer of V: sgd (the paper's step) | adam
    actor_squash: str = setting(
        "clip", choices=choices.SQUASHES, state=True
    )  # clip (h = phi^T vartheta, clipped when acting) | tanh (see algo=actor_critic)
    actor_odd: bool = setting(False, state=True)  # h(-x) = -h(x) by construction (see algo=actor_critic)
    fisher_rate: float = setting(
        0.01, UNIT_OPEN_LOW
    )  # plain: F_k <- (1 - rate) F_k + rate mean psi psi^T (Bhatnagar et al.'s G, Algorithm 2)
    fisher_ridge: float = setting(1e-3, POSITIVE)  # plain: (F_k + ridge I)^-1
    natural_gradient: str = setting(
        "incremental", choices=choices.NATURAL_GRADIENTS, state=True
    )  # incremental (w by SGD on every transition, Bhatnagar et al. 2009) | episodic (w by least squares on whole episodes, Peters & Schaal 2008) | lstd (v and w by LSTD-Q(lambda), their Table 1)
    episodes_per_update: int = setting(
        64, AT_LEAST_1
    )  # episodic: finished episodes of the current policy per actor step
    episodic_baseline: str = setting(
        "constant", choices=choices.EPISODIC_BASELINES, state=True
    )  # episodic: regress R_i (constant: the paper's J alone) or R_i - V(x_0) (critic: the TD critic's value)
    lstd_lambda: float = setting(0.0, UNIT)  # lstd: the trace decay lambda of LSTD-Q(lambda)
    lstd_forget: float = setting(
        0.0, UNIT
    )  # lstd: z, A, b scaled by beta after each actor step (0: start afresh)
    angle_tolerance: float = setting(
        5.0, (0, 180, True, False)
    )  # lstd: the actor steps when w turned by at most this many degrees since the previous batch
    exploration: GaussianPolicyConfig = field(default_factory=GaussianPolicyConfig)


@algorithm("actor_critic_replay", "rltorch.algorithms.actor_critic_replay:ReplayActorCritic")
@dataclass
class ReplayActorCriticConfig(ActorReplayConfig):
    """The replay (off-policy) form: a Q-critic Q(x, u), the actor moved along dQ/du (DDPG / TD3).

    DDPG or TD3 losses (``DeterministicActorCriticLoss``) on minibatches from a uniform replay buffer, target
    networks by Polyak averaging, the same Gaussian exploration and approximators as the online
    actor-critic (the critic reads [state, action]).
    """

    name: str = "actor_critic_replay"
    loss: str = setting(
        "td3", choices=choices.REPLAY_LOSSES, state=True
    )  # ddpg | td3 (twin critics, target smoothing, delayed actor)
    update: str = setting(
        "standard", choices=choices.UPDATES, state=True
    )  # the critics' rule: standard (TD regression) | averaging (deck 001's rule on the head, normalized features)
    trunk: str = setting(
        "standard", choices=choices.TRUNK_MODES, state=True
    )  # the critics' trunk under update=averaging: frozen | averaging | standard (TD loss with the head held)
    reduction: str = setting(
        "mean", choices=choices.REDUCTIONS, state=True
    )  # the averaging loss over the batch: mean | sum | per_parameter (each head entry steps toward the w-weighted mean of its batch targets)
    critic_lr: float = setting(1e-3, POSITIVE)  # critic learning rate (Adam)
    head_optimizer: str | None = setting(
        None, choices=choices.OPTIMIZERS, state=True
    )  # optimizer of the critics' heads theta: adam | sgd (sgd with head_lr <= 1 keeps update=averaging's bound); null = adam
    head_lr: float | None = setting(
        None, POSITIVE
    )  # learning rate of the critics' heads; null = critic_lr (the trunk keeps critic_lr)
    actor_lr: float = setting(1e-3, POSITIVE)  # actor learning rate (Adam)
    actor_squash: str = setting(
        "tanh", choices=choices.SQUASHES, state=True
    )  # tanh | clip (see algo=actor_critic)
    actor_odd: bool = setting(False, state=True)  # h(-x) = -h(x) by construction (see algo=actor_critic)
    buffer_size: int = 200_000
    updates_per_step: float = 1.0
    policy_delay: int | None = setting(
        None, AT_LEAST_1
    )  # actor and target updates every policy_delay critic updates; null: 2 under td3, 1 under ddpg
    policy_noise: float = setting(
        0.2, AT_LEAST_0
    )  # td3: target smoothing noise std (fraction of the action half-range)
    noise_clip: float = setting(
        0.5, AT_LEAST_0
    )  # td3: clip of the smoothing noise (fraction of the action half-range)
    grad_clip: float | None = None
    action_l2: float = setting(
        0.0, AT_LEAST_0
    )  # actor loss + action_l2 * mean((h(x) - mid) / half)^2 (HER baselines: 1.0)
    target_low: float | None = setting(
        None, ANY
    )  # clip the TD target y from below; null = no clip (HER baselines: -1 / (1 - gamma))
    target_high: float | None = setting(
        None, ANY
    )  # clip y from above; null = no clip (HER baselines: 0 for rewards <= 0)
    exploration: SigmaConfig = field(default_factory=lambda: SigmaConfig(start=0.1))


@algorithm("sac", "rltorch.algorithms.sac:SAC")
@dataclass
class SACConfig(ActorReplayConfig):
    """Soft actor-critic (Haarnoja et al. 2018): a tanh-squashed Gaussian actor, twin Q-critics with
    Polyak targets and the entropy temperature alpha tuned toward a target entropy.

    Critic: y = r + gamma (1 - terminated) [min_k Q^-_k(x', u') - alpha log pi(u'|x')], u' ~ pi(.|x');
    actor: min mean [alpha log pi(u|x) - min_k Q_k(x, u)], u ~ pi(.|x) reparameterised; temperature:
    min -log alpha mean [log pi(u|x) + target_entropy]. Defaults are Stable-Baselines3's.
    """

    name: str = "sac"
    gamma: float = 0.99
    reward_scale: float = 1.0
    buffer_size: int = 1_000_000
    updates_per_step: float = 1.0
    grad_clip: float | None = None
    actor_lr: float = setting(3e-4, POSITIVE)  # actor learning rate (Adam)
    critic_lr: float = setting(3e-4, POSITIVE)  # critics' learning rate (Adam)
    alpha_lr: float = setting(3e-4, POSITIVE)  # learning rate of log alpha (Adam)
    init_alpha: float = setting(1.0, POSITIVE)  # alpha at the start (the value kept with fixed_alpha)
    target_entropy: float | None = setting(
        None, ANY
    )  # entropy alpha is tuned toward, of the action scaled to [-1, 1]^d; null = -action_dim
    fixed_alpha: bool = setting(False, state=True)  # keep alpha = init_alpha (log alpha not optimised)
    num_critics: int = setting(2, AT_LEAST_1, state=True)  # Q-critics whose minimum is used (2: twin)
    log_std_min: float = setting(-20.0, ANY)  # the actor's log sigma is clamped to [log_std_min, log_std_max]
    log_std_max: float = setting(2.0, ANY)


@algorithm("fuzzy_q_iteration", "rltorch.algorithms.fuzzy_q_iteration:FuzzyQIteration")
@dataclass
class FuzzyQIterationConfig(AlgorithmConfig):
    """Fuzzy Q-iteration (deck 000 slides 22, 38-40): a planner. The Q of ``approximator=fuzzy``
    (theta_{i,u} at the cores x_i) is computed from the env's own model by sweeps of the averaging
    backup theta_{i,u} <- r(x_i, u) + gamma^k max_u' sum_j phi_j(f^k(x_i, u)) theta_{j,u'}; no env
    steps. The step of its logs, evaluations and checkpoints is the sweep count."""

    name: str = "fuzzy_q_iteration"
    gamma: float = 0.99  # discount per model step
    reward_scale: float = setting(1.0, POSITIVE, state=True)  # plan on r * reward_scale
    substeps: int = setting(
        1, AT_LEAST_1, state=True
    )  # model steps per decision (the action held k steps; evaluation decides every step)
    tol: float = setting(1e-6, POSITIVE)  # stop when max |theta_new - theta| / max(1, max |theta_new|) <= tol
    max_sweeps: int = setting(20_000, AT_LEAST_1)  # stop after this many sweeps at the latest
    dtype: str = setting(
        "float32", choices=choices.DTYPES, state=True
    )  # float32 | float64: the precision of the planning iterate
