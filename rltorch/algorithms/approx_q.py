"""Approximate Q-learning with experience replay (deck 000 slides 36-45), ``algo=approx_q``.

A TorchRL collector acts epsilon-greedily in Q (continuous actions through an :class:`ActionGrid`);
transitions go to a uniform replay buffer; each update is one SGD / Adam step on
:class:`~rltorch.objectives.ApproxQLoss` (the standard rule
theta <- theta + alpha [r + gamma max_u' Q(x', u'; theta^-) - Q(x, u; theta)] dQ/dtheta, or deck
001's averaging rule) on a sampled minibatch, followed by the target-network update (hard copy
or Polyak). Q-learning, SARSA and expected-SARSA targets; double Q.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.modules import QValueModule
from torchrl.objectives import HardUpdate

from rltorch.algorithms.base import Algorithm
from rltorch.algorithms.networks import build_q_network
from rltorch.algorithms.optim import head_trunk_optimizer, optimizer_step
from rltorch.algorithms.replay import build_replay_buffer
from rltorch.choices import (
    LOSS_FUNCTIONS,
    OPTIMIZERS,
    REDUCTIONS,
    TARGET_UPDATES,
    TARGETS,
    TRUNK_MODES,
    UPDATES,
)
from rltorch.errors import ConfigError, check_choice, check_positive
from rltorch.exploration import EpsilonGreedy, EpsilonSchedule
from rltorch.objectives import ApproxQLoss
from rltorch.objectives.updaters import ForeachSoftUpdate


def build_loss(cfg_algo, value_network) -> ApproxQLoss:
    check_choice(cfg_algo["update"], "algo.update", UPDATES)  # DictConfig.update is a method
    check_choice(cfg_algo.target, "algo.target", TARGETS)
    check_choice(cfg_algo.trunk, "algo.trunk", TRUNK_MODES)
    check_choice(cfg_algo.loss_function, "algo.loss_function", LOSS_FUNCTIONS)
    check_choice(cfg_algo.target_update, "algo.target_update", TARGET_UPDATES)
    check_choice(cfg_algo.reduction, "algo.reduction", REDUCTIONS)
    if cfg_algo.double_q and cfg_algo.target_update == "none":
        raise ConfigError("algo.double_q=true needs a target network: algo.target_update=hard or soft")
    return ApproxQLoss(
        value_network,
        gamma=cfg_algo.gamma,
        update=cfg_algo["update"],
        target=cfg_algo.target,
        delay_value=cfg_algo.target_update != "none",
        double_q=cfg_algo.double_q,
        trunk=cfg_algo.trunk,
        loss_function=cfg_algo.loss_function,
        reduction=cfg_algo.reduction,
    )


def build_target_updater(cfg_algo, loss: ApproxQLoss) -> HardUpdate | ForeachSoftUpdate | None:
    """Hard copy every ``target_period`` updates, or Polyak averaging with ``tau``; None without a target."""
    if cfg_algo.target_update == "hard":
        if int(cfg_algo.target_period) < 1:
            raise ConfigError(f"algo.target_period must be >= 1, got {cfg_algo.target_period}")
        # TorchRL's HardUpdate copies when its counter, advanced after every non-copying step,
        # equals the interval: every interval + 1 steps (measured), hence period - 1
        return HardUpdate(loss, value_network_update_interval=int(cfg_algo.target_period) - 1)
    if cfg_algo.target_update == "soft":
        return ForeachSoftUpdate(loss, tau=float(cfg_algo.tau))
    return None


def build_optimizer(cfg_algo, loss: ApproxQLoss, kernels: str = "foreach"):
    """One ``algo.optimizer`` at ``algo.lr``; with ``algo.head_optimizer`` / ``algo.head_lr`` set, the
    head theta gets its own optimizer and learning rate (:class:`HeadTrunkOptimizer`)."""
    check_choice(cfg_algo.optimizer, "algo.optimizer", OPTIMIZERS)
    return head_trunk_optimizer(
        loss.named_parameters(),
        cfg_algo.optimizer,
        check_positive(cfg_algo.lr, "algo.lr"),
        cfg_algo.get("head_optimizer"),
        cfg_algo.get("head_lr"),
        kernels=kernels,
    )


def build_exploration(cfg_exploration, num_actions: int) -> EpsilonGreedy:
    schedule = EpsilonSchedule(
        cfg_exploration.schedule,
        float(cfg_exploration.start),
        float(cfg_exploration.end),
        int(cfg_exploration.steps),
        name="algo.exploration",
    )
    return EpsilonGreedy(num_actions, schedule)


class ApproxQ(Algorithm):
    """Epsilon-greedy acting in Q(x, .; theta), replayed minibatch updates of :class:`ApproxQLoss`."""

    discrete_actions = True
    mixed_precision = True

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        self.value_network = build_q_network(cfg.approximator, self.network_info)
        if self.value_network.in_keys[0] == "state":
            self.observation_key = "state"
        self.greedy_policy = self.policy(self.value_network, QValueModule(action_space="categorical"))
        self.exploration = build_exploration(algo.exploration, info.num_actions)
        self.acting_policy = TensorDictSequential(self.greedy_policy, self.exploration)
        self.eval_policy = self.greedy_policy
        self.loss = build_loss(algo, self.value_network)
        self.optimizer = build_optimizer(algo, self.loss, self.optimizer_kernels)
        self.target_updater = build_target_updater(algo, self.loss)
        self.replay_buffer = build_replay_buffer(
            algo, cfg.train.device, info, int(algo.frames_per_batch) // int(cfg.env.num_envs)
        )
        self.target = algo.target
        self.trainable = [p for p in self.loss.parameters() if p.requires_grad]

    def transitions(self, batch: TensorDictBase) -> TensorDictBase:
        data = super().transitions(batch)
        if self.target == "sarsa":
            # SARSA's u' for replay: drawn from the current behaviour policy at x' (the on-policy target)
            with torch.no_grad():
                probe = data.get("next").select(*self.acting_policy.in_keys)
                self.acting_policy(probe)
            data.set(("next", "action"), probe.get("action"))
        return data

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        if self.target == "expected_sarsa":
            data.set("epsilon", torch.full(data.batch_size, self.exploration.epsilon))
        out = self.loss(data)
        loss = out["loss_q"]
        grad_norm = optimizer_step(self.optimizer, loss, self.trainable, self.grad_clip)
        if self.target_updater is not None:
            self.target_updater.step()
        return {
            "loss_q": loss.detach(),
            "td_error": out["td_error"],
            "q_mean": out["q_mean"],
            "target_mean": out["target_mean"],
            "grad_norm": grad_norm,
        }

    def optimizers(self) -> dict:
        return {"q": self.optimizer}

    def extra_state(self) -> dict:
        return {"target_updater_counter": int(getattr(self.target_updater, "counter", 0))}

    def load_extra_state(self, state: dict) -> None:
        if isinstance(self.target_updater, HardUpdate):
            self.target_updater.counter = int(state["target_updater_counter"])

    def progress(self) -> dict[str, str]:
        return {"epsilon": f"{self.exploration.epsilon:.2f}"}

    def scalars(self) -> dict[str, float]:
        return {"charts/epsilon": self.exploration.epsilon, **super().scalars()}

    def networks(self) -> dict:
        return {"q": self.loss.value_network}

    def value_and_action(self, observation):
        return greedy_value_and_action(self, self.value_network, observation)


def greedy_value_and_action(algorithm: Algorithm, value_network, observation):
    """(max_u Q(x, u), the greedy action's value) for the surfaces; None without action values."""
    if algorithm.info.action_values is None:
        return None
    q = value_network.module(algorithm.network_observation(observation))
    value, greedy = q.max(-1)
    return value, algorithm.info.action_values[greedy]
