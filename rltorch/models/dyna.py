"""Dyna for the replay learners: a model of the system trained on the run's transitions, and
imagined transitions from it mixed into every minibatch (deck 000 slide 57, "learn a model of the
system to generate new data"; Sutton 1990, Dyna; Janner et al. 2019, short model rollouts).

Per learner update, on a replayed minibatch of B real transitions:

1. one model step on the real minibatch (every ``model.train_every`` updates; an ensemble);
2. n = round(``model.dyna_ratio`` B) rows are replaced by imagined transitions: rollouts of
   ``model.horizon`` steps from the first ceil(n / horizon) replayed observations, actions from
   the acting policy (exploration included), (z', r) from the model (a random ensemble member per
   row), never terminating: the plants Dyna is offered for do not terminate.

Before a collected batch enters the buffer, the model predicts it: ``model/observation_rmse`` and
``model/reward_rmse`` are one-step errors on transitions it has never trained on (a least-squares
model, ``model=local_linear``, then adds them to its fit: it learns from each real transition once,
not from replayed minibatches). ``model/imagined_share`` is the share of imagined rows among those
the learner updated on since the last log (0 until the model is first fitted).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from rltorch.approximators.features import OnInput, RBFGrid
from rltorch.errors import ConfigError
from rltorch.models.dynamics import EnsembleDynamics, ExactModel, LocalLinearDynamics, one_step_error


def build_dyna(cfg_model, info, algorithm, name: str) -> Dyna | None:
    """The Dyna of ``cfg.model`` for ``algorithm`` (``algo=name``; None without a model); one
    ConfigError where the learner or the env cannot take one."""
    if cfg_model is None:
        return None
    model_gradient_alone = algorithm.actor_gradient == "model" and float(cfg_model.dyna_ratio) == 0.0
    if algorithm.discrete_actions or (algorithm.replay_buffer is None and not model_gradient_alone):
        raise ConfigError(
            f"model={cfg_model.name} needs a continuous-action replay learner (algo=actor_critic_replay or "
            f"algo=sac), or the online actor-critic with the model gradient alone (algo=actor_critic "
            f"algo.actor_gradient=model model.dyna_ratio=0); algo={name} is not one"
        )
    if info.goal_dim:
        raise ConfigError(
            f"model={cfg_model.name}: env {info.name!r} is goal-conditioned; a model of its goals is not "
            "built yet (drop model=)"
        )
    if info.terminates:
        raise ConfigError(
            f"model={cfg_model.name}: env {info.name!r} terminates, and imagined transitions never do; "
            "use a plant that does not terminate (the pendulums, the DC motor, gym_pendulum)"
        )
    if cfg_model.name == "exact":
        if info.model is None or info.state is None:
            raise ConfigError(
                f"model=exact needs an env that declares its dynamics and its state box; {info.name!r} does not "
                "(use model=mlp_ensemble)"
            )
        model = ExactModel(info.model, info.state.from_observation, info.state.to_observation)
    elif cfg_model.name == "local_linear":
        if info.state is None:
            raise ConfigError(
                f"model=local_linear needs an env that declares its state box (the RBF grid's); {info.name!r} "
                "does not (use model=mlp_ensemble)"
            )
        state = info.state
        grid = RBFGrid(
            state.low,
            state.high,
            int(cfg_model.num_centers),
            width=cfg_model.width,
            periodic=state.periodic,
            normalized=True,
        )
        observation_is_state = isinstance(state.from_observation, nn.Identity)
        model = LocalLinearDynamics(
            OnInput(grid, state.from_observation, info.observation_dim),
            info.observation_dim,
            info.action_dim,
            ridge=float(cfg_model.ridge),
            refit_every=int(cfg_model.refit_every),
            periodic=state.periodic if observation_is_state else (),
            low=state.low,
            high=state.high,
        )
    else:
        model = EnsembleDynamics(
            info.observation_dim,
            info.action_dim,
            ensemble=int(cfg_model.ensemble),
            hidden=list(cfg_model.hidden),
        )
    return Dyna(
        model,
        algorithm.acting_policy,
        ratio=float(cfg_model.dyna_ratio),
        horizon=int(cfg_model.horizon),
        lr=float(cfg_model.lr),
        train_every=int(cfg_model.train_every),
        observation_key=algorithm.observation_key,
        reward_scale=1.0 if cfg_model.name != "exact" else algorithm.reward_scale,
    )


class Dyna(nn.Module):
    """The model, its optimizer, and the mixing of imagined transitions into replayed minibatches."""

    def __init__(
        self,
        model: nn.Module,
        policy: nn.Module,
        *,
        ratio: float,
        horizon: int,
        lr: float,
        train_every: int = 1,
        observation_key: str = "observation",
        reward_scale: float = 1.0,
    ):
        super().__init__()
        self.model = model
        self.policy = [policy]  # not a submodule: the learner owns (and checkpoints) it
        self.ratio, self.horizon, self.train_every = float(ratio), int(horizon), int(train_every)
        self.observation_key, self.reward_scale = observation_key, float(reward_scale)
        self.learned = not isinstance(model, ExactModel)
        self.least_squares = isinstance(model, LocalLinearDynamics)
        gradient = isinstance(model, EnsembleDynamics)
        self.optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True) if gradient else None
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))
        self.errors: dict[str, float] = {}
        self.last_loss = float("nan")
        self.rows = [0, 0]  # (imagined, all) rows of the minibatches since the last scalars()

    def _arrays(self, data: TensorDictBase):
        """(z, u, z', r) of the transitions, flattened to [B, ..] (an online batch is [copies, steps])."""
        key = self.observation_key
        data = data.reshape(-1)
        return (
            data.get(key),
            data.get("action"),
            data.get(("next", key)),
            data.get(("next", "reward")),
        )

    def observe(self, data: TensorDictBase) -> None:
        """One-step errors on freshly collected transitions (before the model learns from them); a
        least-squares model then adds them to its sums (each real transition once)."""
        arrays = self._arrays(data)
        if self.least_squares:
            if self.model.fitted:
                self.errors = one_step_error(self.model, *arrays)
            self.model.add(*arrays)
        elif not self.learned or int(self.steps) > 0:
            self.errors = one_step_error(self.model, *arrays)

    @property
    def ready(self) -> bool:
        """Whether the model has been fitted once (imagined rows come only from then on)."""
        if self.least_squares:
            return self.model.fitted
        return not self.learned or int(self.steps) >= self.train_every

    def train_model(self, data: TensorDictBase) -> None:
        if self.optimizer is None:
            return
        self.steps += 1
        if int(self.steps) % self.train_every:
            return
        arrays = self._arrays(data)
        self.model.fit_statistics(*arrays)
        loss = self.model.loss(*arrays)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.last_loss = float(loss.detach())

    @torch.no_grad()
    def imagine(self, data: TensorDictBase, count: int) -> TensorDictBase:
        """``count`` imagined transitions, in the layout (and with the extra keys) of ``data``'s rows."""
        key = self.observation_key
        starts = math.ceil(count / self.horizon)
        z = data.get(key)[:starts]
        rows = []
        for _ in range(self.horizon):
            acted = self.policy[0](TensorDict({key: z}, batch_size=[z.shape[0]]))
            u = acted.get("action")
            next_z, reward = self.model(z, u, sample=True)
            reward = reward * self.reward_scale
            rows.append((z, u, next_z, reward))
            z = next_z
        z, u, next_z, reward = (torch.cat(parts)[:count] for parts in zip(*rows, strict=True))
        imagined = data[:count].clone()
        imagined.set(key, z.to(imagined.get(key).dtype))
        imagined.set("action", u.to(imagined.get("action").dtype))
        imagined.set(("next", key), next_z.to(imagined.get(key).dtype))
        imagined.set(("next", "reward"), reward.to(imagined.get(("next", "reward")).dtype))
        for flag in ("terminated", "done", "truncated"):
            if ("next", flag) in imagined.keys(include_nested=True):
                imagined.set(("next", flag), torch.zeros_like(imagined.get(("next", flag))))
        return imagined

    def mix(self, data: TensorDictBase) -> TensorDictBase:
        """The model's step on ``data``, then its first round(ratio B) rows replaced by imagined ones."""
        self.train_model(data)
        count = round(self.ratio * data.shape[0])
        if not self.ready:
            count = 0
        self.rows[0] += count
        self.rows[1] += data.shape[0]
        if count == 0:
            return data
        return torch.cat([self.imagine(data, count), data[count:]])

    def scalars(self) -> dict[str, float]:
        """``model/observation_rmse``, ``model/reward_rmse`` (held out), ``model/imagined_share`` (of the
        rows the learner updated on since the last call) and ``losses/loss_model``."""
        values = {f"model/{key}": value for key, value in self.errors.items()}
        if self.rows[1]:
            values["model/imagined_share"] = self.rows[0] / self.rows[1]
            self.rows = [0, 0]
        if self.learned and math.isfinite(self.last_loss):
            values["losses/loss_model"] = self.last_loss
        return values
