"""The shape every algorithm has, so the training loop needs no branch on which one it runs.

An :class:`Algorithm` is built from the composed config and the env's :class:`EnvInfo`, and hands
the loop (Tianshou's split of learning algorithm and acting policy):

- ``acting_policy`` (explores under TorchRL's ``ExplorationType.RANDOM``, what the collector uses)
  and ``eval_policy`` (greedy / mean action, run under ``DETERMINISTIC``);
- ``transitions(batch)``: what a collector batch contributes to learning (keys, reward scale);
- ``replay_buffer`` (a TorchRL ``ReplayBuffer``, or None for online learners, which learn from
  each batch once) and ``num_updates`` (how many ``update`` calls follow a batch);
- ``update(data) -> stats``: one update (all its optimizer steps) with detached diagnostics;
  keys ``loss_*`` are logged under ``losses/``, ``grad_norm*`` under ``diagnostics/``, the rest
  under ``values/``;
- ``checkpoint_state()`` / ``load_checkpoint_state()``: networks, target networks, exploration
  schedules, optimizers and the replay buffer (TorchRL's own ``state_dict``);
- ``scalars()`` (``charts/epsilon``, ``charts/sigma``, ...), ``networks()`` (histograms, norms)
  and ``value_and_action(observation)`` for the value / policy surfaces (deck 000 slide 55).
"""

from __future__ import annotations

import contextlib
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn

from rltorch.algorithms.networks import build_network_input
from rltorch.algorithms.optim import LearningRateSchedule
from rltorch.algorithms.schemas import ALGORITHMS
from rltorch.envs.spec import EnvInfo
from rltorch.errors import ConfigError, check_discount, check_positive
from rltorch.settings import validate


def has_native_bf16(device: str) -> bool:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: AVX512-BF16 or AMX on a CPU (2.9 x
    float32's speed for FetchPush's 3 x 256 update on a Zen 5 core; an AVX2 CPU emulates them at
    1/70 of float32's), or a GPU with bfloat16 support."""
    if device.startswith("cuda"):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


class Algorithm(nn.Module):
    """Base class: subclasses set the policies, networks, optimizers and ``update``."""

    discrete_actions: ClassVar[bool] = True  # the env's action is an index (continuous envs get a grid)
    uses_actor: ClassVar[bool] = False  # reads the ``actor`` config group
    collects: ClassVar[bool] = True  # learns from env steps (a planner sweeps the env's model instead)
    step_unit: ClassVar[str] = (
        "env_steps"  # the x-axis of logs, evaluations and checkpoints: env_steps | updates
    )
    step_name: ClassVar[str] = "step"  # what one unit is called in titles ("sweep" for a planner)
    surface_labels: ClassVar[tuple[str, str]] = ("max_u Q(x, u)", "greedy u")  # value_and_action's panels
    mixed_precision: ClassVar[bool] = False  # its update runs under train.precision=bf16 (network learners)

    acting_policy: nn.Module
    eval_policy: nn.Module
    exploration: nn.Module | None  # EpsilonGreedy or GaussianExploration (step(frames)); None: no schedule
    replay_buffer = None

    def __init__(self, cfg, info: EnvInfo):
        super().__init__()
        algo = cfg.algo
        validate(ALGORITHMS[algo.name].schema, algo, "algo.")
        if self.uses_actor and cfg.get("actor") is None:
            raise ConfigError(
                f"algo={algo.name!r} needs an actor approximator: add actor=<mlp|rbf|fuzzy|cmac>"
            )
        if not self.uses_actor and cfg.get("actor") is not None:
            raise ConfigError(f"algo={algo.name!r} has no actor; drop actor={cfg.actor.name}")
        self.info = info
        self.precision = cfg.train.get("precision", "fp32")
        self.optimizer_kernels = cfg.train.get("optimizer_kernels", "foreach")
        if self.precision != "fp32":
            self._check_precision(algo.name, str(cfg.train.get("device", "cpu")))
        self.exploration = None  # set by learners that explore with a schedule
        self.dyna = None  # a model of the system and its imagined transitions (``model=``, attach_model)
        self.actor_gradient = algo.get("actor_gradient", "critic")  # critic | model (SVG(1), attach_model)
        # goal-conditioned envs and algo.input_norm: networks read z = norm([x, g]) ("network_input")
        self.network_input, self.network_info = build_network_input(algo, info)
        self.gamma = check_discount(algo.gamma, "algo.gamma")
        self.reward_scale = float(algo.reward_scale)
        self.frames_per_batch = int(algo.get("frames_per_batch", 0))
        self.learning_starts = int(algo.get("learning_starts", 0))
        self.updates_per_step = float(algo.get("updates_per_step") or 0.0)
        self.grad_clip = algo.get("grad_clip")
        if self.grad_clip is not None:
            check_positive(self.grad_clip, "algo.grad_clip")
        self.lr_schedule = None  # every optimizer's rates times f(k / S) (algo.lr_schedule), set in observe
        schedule = algo.get("lr_schedule")
        if schedule is not None:
            lr_schedule = LearningRateSchedule(
                schedule.schedule, schedule.end, schedule.get("steps") or cfg.train.total_steps
            )
            self.lr_schedule = None if lr_schedule.constant else lr_schedule
        self.lr_factor = 1.0

    # -- experience -----------------------------------------------------------------------------
    observation_key = (
        "observation"  # what the collector's observation is stored under ("state" for one-hot Q)
    )

    def policy(self, *modules: nn.Module) -> nn.Module:
        """``modules`` run in turn, behind the :class:`NetworkInput` when the networks read one
        (a single module without one is returned as it is)."""
        if self.network_input is None:
            return modules[0] if len(modules) == 1 else TensorDictSequential(*modules)
        return TensorDictSequential(self.network_input, *modules)

    def transition_keys(self) -> list:
        keys = [self.observation_key]
        if self.info.goal_dim:
            keys += ["desired_goal", "achieved_goal"]
        step = ["action", ("next", "reward"), ("next", "terminated"), ("next", "done")]
        return keys + [("next", key) for key in keys] + step

    def transitions(self, batch: TensorDictBase) -> TensorDictBase:
        """The batch's learning data: the transition keys, rewards scaled by ``algo.reward_scale``.

        Replay learners get it flattened env-major ([copies, steps] -> [copies * steps]), so each
        copy's episodes stay contiguous (what hindsight relabelling needs). The input normaliser's
        statistics are updated here, from every collected transition.
        """
        data = batch.select(*self.transition_keys())
        if self.replay_buffer is not None:
            data = data.reshape(-1)
        if self.reward_scale != 1.0:
            data.set(("next", "reward"), data.get(("next", "reward")) * self.reward_scale)
        if self.network_input is not None:
            self.network_input.update_stats(data)
        if self.dyna is not None:
            self.dyna.observe(data)
        return data

    def attach_model(self, cfg_model, name: str) -> None:
        """``model=``: Dyna's model of the system (:mod:`rltorch.models.dyna`), once the learner is built;
        under ``algo.actor_gradient=model`` also the actor's lookahead through it (SVG(1),
        :mod:`rltorch.objectives.model_gradient`)."""
        from rltorch.models.dyna import build_dyna

        self.dyna = build_dyna(cfg_model, self.info, self, name)
        if self.actor_gradient != "model":
            return
        if self.dyna is None:
            raise ConfigError(
                f"algo.actor_gradient=model (algo={name}) needs a model of the system: add model=mlp_ensemble, "
                "model=local_linear or model=exact (model.dyna_ratio=0 for the model gradient alone)"
            )
        from rltorch.objectives.model_gradient import ModelActionValue

        self.loss.lookahead = ModelActionValue(
            self.dyna.model,
            self.model_gradient_value(),
            gamma=self.gamma,
            reward_scale=self.dyna.reward_scale,
            observation_key=self.observation_key,
            encode=None if self.network_input is None else self.network_observation,
        )

    def model_gradient_value(self):
        """V(z) [.., 1] of the networks' input z, which the model lookahead bootstraps from (actor-critics
        that take ``algo.actor_gradient``)."""
        raise NotImplementedError

    def prepare(self, data: TensorDictBase) -> TensorDictBase:
        """A (replayed, relabelled) batch as the networks read it: z for x and x' when they read one;
        with a model, part of it imagined (Dyna)."""
        if self.dyna is not None:
            data = self.dyna.mix(data)
        return data if self.network_input is None else self.network_input.prepare(data)

    def num_updates(self, frames: int, env_steps: int, credit: float) -> tuple[int, float]:
        """Updates after a batch of ``frames`` env steps, and the carried fractional credit.

        Replay learners: ``updates_per_step * frames`` once ``learning_starts`` steps are done and
        the buffer holds a minibatch; online learners (no replay buffer): one per batch.
        """
        if self.replay_buffer is None:
            return int(env_steps >= self.learning_starts), credit
        if env_steps < self.learning_starts or len(self.replay_buffer) < self.replay_buffer.batch_size:
            return 0, credit
        credit += float(self.updates_per_step) * frames
        count = int(credit)
        return count, credit - count

    def observe(self, frames: int, env_steps: int) -> None:
        """Advance the exploration schedule (if any) by ``frames`` env steps and set the learning
        rates of ``algo.lr_schedule`` for the run's ``env_steps`` (the updates on this batch use them)."""
        if self.exploration is not None:
            self.exploration.step(frames)
        if self.lr_schedule is not None:
            self.lr_factor = self.lr_schedule.apply(self.optimizers().values(), env_steps)

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _check_precision(self, name: str, device: str) -> None:
        if not self.mixed_precision:
            from rltorch.algorithms import algorithm_class

            takes = [n for n in ALGORITHMS if algorithm_class(n).mixed_precision]
            raise ConfigError(
                f"train.precision={self.precision} is for the network learners ({', '.join(takes)}); "
                f"algo={name} takes train.precision=fp32"
            )
        if not has_native_bf16(device):
            raise ConfigError(
                f"train.precision=bf16 needs bfloat16 matrix units (AVX512-BF16 or AMX on a CPU, a bf16 "
                f"GPU); this {device} ({torch.backends.cpu.get_cpu_capability()}) emulates bfloat16 at "
                "tens of times the cost of float32: use train.precision=fp32"
            )

    def update_precision(self):
        """The context ``update`` runs in: ``torch.autocast`` to bfloat16 under ``train.precision=bf16``
        (matrix products in bfloat16 with float32 accumulation, losses and weights in float32)."""
        if self.precision != "bf16":
            return contextlib.nullcontext()
        device = next(self.parameters(), torch.empty(0)).device.type
        return torch.autocast(device, dtype=torch.bfloat16)

    # -- the run's length and what it shows -----------------------------------------------------
    def budget(self, cfg) -> int:
        """How many ``step_unit`` the run lasts: ``train.total_steps`` env steps."""
        return int(cfg.train.total_steps)

    @property
    def finished(self) -> bool:
        """True once the algorithm is done before its budget (a planner that converged)."""
        return False

    def finish_note(self, step: int, budget: int) -> str | None:
        """A line for the log when the run ends (why it ended), or None."""
        return None

    def progress(self) -> dict[str, str]:
        """What the progress bar shows beside the step count (the exploration rate, ...)."""
        return {}

    # -- checkpoints ----------------------------------------------------------------------------
    def optimizers(self) -> dict:
        raise NotImplementedError

    def extra_state(self) -> dict:
        return {}

    def load_extra_state(self, state: dict) -> None:
        pass

    def all_optimizers(self) -> dict:
        """The learner's optimizers and the model's (``model``), as checkpoints hold them."""
        optimizers = dict(self.optimizers())
        if self.dyna is not None and self.dyna.optimizer is not None:
            optimizers["model"] = self.dyna.optimizer
        return optimizers

    def checkpoint_state(self) -> dict:
        return {
            "modules": self.state_dict(),
            "optimizers": {name: opt.state_dict() for name, opt in self.all_optimizers().items()},
            "replay": None if self.replay_buffer is None else self.replay_buffer.state_dict(),
            "extra": self.extra_state(),
        }

    def load_checkpoint_state(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        optimizers = self.all_optimizers()
        if set(state["optimizers"]) != set(optimizers):
            raise ValueError(f"optimizers {sorted(state['optimizers'])} != {sorted(optimizers)}")
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(state["optimizers"][name])
        if (state["replay"] is None) != (self.replay_buffer is None):
            raise ValueError("replay buffer present in only one of checkpoint and run")
        if self.replay_buffer is not None:
            self.replay_buffer.load_state_dict(state["replay"])
        self.load_extra_state(state["extra"])

    # -- diagnostics ----------------------------------------------------------------------------
    def scalars(self) -> dict[str, float]:
        values = {}
        if self.lr_schedule is not None:
            values["charts/lr_factor"] = self.lr_factor
        if self.replay_buffer is not None:
            values["charts/buffer_size"] = float(len(self.replay_buffer))
        if self.dyna is not None:
            values.update(self.dyna.scalars())
        return values

    def networks(self) -> dict[str, nn.Module]:
        raise NotImplementedError

    def network_observation(self, observation: torch.Tensor) -> torch.Tensor:
        """Observations [.., d] as the networks read them (normalised under ``algo.input_norm``)."""
        if self.network_input is None:
            return observation
        if self.info.goal_dim:
            raise ValueError("a goal-conditioned network reads [observation, goal], not an observation alone")
        norm = self.network_input.norm
        return observation if norm is None else norm(observation)

    def value_and_action(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """V(x) (or max_u Q) [..] and the policy's action [.., d] at observations (surfaces)."""
        return None
