"""Online learning on finite MDPs: Q-learning, SARSA and online value iteration, batched.

:func:`learn_online` runs E independent learners at once, learner e acting in env copy e: the
Q-function is a :class:`LinearQ` with ``ensemble=(E,)`` (one-hot features give the tabular
Q-table) and each step is one plain SGD step with learning rate alpha on
:class:`~rltorch.objectives.ApproxQLoss` summed over learners, which is exactly the per-learner
update of deck 000 slide 24 (tabular), deck 001 (standard / averaging linear Q-learning, SARSA).

:func:`online_value_iteration` is deck 001's online value iteration on a state-value
approximator V(s) = phi(s)^T theta: a model-based backup y(s) = max_a sum_s' P (R + gamma V(s'))
applied only at the visited states, with the same standard / averaging losses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule

from rltorch.approximators.features import FeatureMap
from rltorch.approximators.heads import LinearQ
from rltorch.choices import UPDATES
from rltorch.envs.finite import FiniteMDPEnv
from rltorch.errors import ConfigError, check_choice, check_discount, check_positive
from rltorch.exploration import EpsilonSchedule, epsilon_greedy
from rltorch.mdp import FiniteMDP
from rltorch.objectives.approx_q import ApproxQLoss
from rltorch.objectives.functional import averaging_loss, standard_loss

AGENT_SEED_OFFSET = 7_919_011
"""The agent's generator must not replay the env's stream: equal seeds correlate exploration with starts."""


@dataclass
class OnlineResult:
    q_function: LinearQ
    steps: int
    episodes: torch.Tensor
    returns: list[torch.Tensor] = field(default_factory=list)

    def q_table(self, observations: torch.Tensor) -> torch.Tensor:
        """Q for every state of the MDP: [E, S, A] from observations [S, d] (or indices [S])."""
        ensemble = self.q_function.ensemble
        x = observations.unsqueeze(1).expand((observations.shape[0],) + ensemble + observations.shape[1:])
        with torch.no_grad():
            return self.q_function(x).movedim(0, len(ensemble))


def learn_online(
    env: FiniteMDPEnv,
    features: FeatureMap,
    *,
    gamma: float,
    alpha: float,
    num_steps: int,
    target: str = "q_learning",
    update: str = "standard",
    exploration: EpsilonSchedule | None = None,
    in_key: str = "state",
    theta0: torch.Tensor | None = None,
    seed: int = 0,
) -> OnlineResult:
    """Q-learning (``target='q_learning'``) or SARSA (``'sarsa'``) with E = env.batch_size learners."""
    check_positive(alpha, "alpha")
    check_discount(gamma)
    check_choice(update, "update", UPDATES)
    if len(env.batch_size) != 1:
        raise ConfigError(
            f"learn_online needs a 1-D batch of env copies, got batch_size {tuple(env.batch_size)}"
        )
    if int(num_steps) < 1:
        raise ConfigError(f"num_steps must be >= 1, got {num_steps}")
    exploration = exploration or EpsilonSchedule("constant", 0.1)
    learners = env.batch_size[0]
    q_function = LinearQ(features, env.mdp.num_actions, ensemble=(learners,))
    if theta0 is not None:
        theta0 = torch.as_tensor(theta0, dtype=q_function.theta.dtype)
        try:
            theta0 = theta0.expand_as(q_function.theta)
        except RuntimeError:
            raise ConfigError(
                f"theta0 must broadcast to {tuple(q_function.theta.shape)} (learners, features, actions), "
                f"got shape {tuple(theta0.shape)}"
            ) from None
        q_function.set_theta(theta0)
    value_network = TensorDictModule(q_function, in_keys=[in_key], out_keys=["action_value"])
    loss = ApproxQLoss(
        value_network, gamma=gamma, update=update, target=target, delay_value=False, reduction="sum"
    )
    optimizer = torch.optim.SGD(loss.parameters(), lr=alpha)
    env.set_seed(seed)
    generator = torch.Generator().manual_seed(seed + AGENT_SEED_OFFSET)

    def act(td, step):
        with torch.no_grad():
            q = loss.value_network.module(td.get(in_key))
        return epsilon_greedy(q, exploration(step), generator)

    td = env.reset()
    td["action"] = act(td, 0)
    episode_return = torch.zeros(learners)
    episodes = torch.zeros(learners, dtype=torch.long)
    returns = []
    for step in range(int(num_steps)):
        td, next_td = env.step_and_maybe_reset(td)
        next_action = act(td["next"], step + 1)
        td["next", "action"] = next_action
        optimizer.zero_grad(set_to_none=True)
        loss(td)["loss_q"].backward()
        optimizer.step()
        done = td["next", "done"].squeeze(-1)
        episode_return += td["next", "reward"].squeeze(-1)
        if done.any():
            returns.append(torch.where(done, episode_return, torch.nan))
            episode_return = torch.where(done, 0.0, episode_return)
            episodes += done.long()
            next_action = torch.where(done, act(next_td, step + 1), next_action)
        td = next_td.set("action", next_action)
    return OnlineResult(q_function, int(num_steps), episodes, returns)


@dataclass
class OnlineVIResult:
    theta: torch.Tensor
    max_abs_theta: torch.Tensor
    diverged: torch.Tensor
    diverged_at: torch.Tensor


def online_value_iteration(
    mdp: FiniteMDP,
    features: torch.Tensor,
    *,
    gamma: float | torch.Tensor,
    alpha: float | torch.Tensor,
    num_steps: int,
    update: str = "standard",
    behaviour: torch.Tensor | None = None,
    runs: int = 1,
    theta0: float | torch.Tensor = 1.0,
    bound: float = 1e6,
    bootstrap_terminal: bool = True,
    seed: int = 0,
) -> OnlineVIResult:
    """Online value iteration with V(s) = phi(s)^T theta at the visited states (deck 001).

    At a visited nonterminal s: y = max_a sum_s' P(s, a, s') (R + gamma V(s')); at a terminal s the
    trial ends with y = 0 and restarts from a start state. ``bootstrap_terminal=True`` values
    terminal successors through the approximator, as deck 001's divergence analysis does
    (theta += alpha ((gamma theta - 0.5 theta) 0.5 h - theta)). ``behaviour`` [A] is the action
    distribution of the exploring agent (uniform by default). ``runs`` independent runs share one
    tensor program; each stops and is flagged ``diverged`` (with its step) once |theta| > bound.
    ``gamma`` and ``alpha`` may be tensors [runs] and ``behaviour`` [runs, A], one setting per run,
    so a whole grid of settings runs as one batch.
    """
    gamma = _per_run(gamma, runs, "gamma")
    alpha = _per_run(alpha, runs, "alpha")
    for value in alpha.unique().tolist():
        check_positive(value, "alpha")
    for value in gamma.unique().tolist():
        check_discount(value)
    discount, step_size = gamma.view(-1, 1, 1, 1), alpha.unsqueeze(-1)
    check_choice(update, "update", UPDATES)
    if features.shape[0] != mdp.num_states:
        raise ConfigError(
            f"features must have {mdp.num_states} rows (one per state), got {features.shape[0]}"
        )
    if update == "averaging":
        features = features / features.sum(-1, keepdim=True).clamp_min(1e-30)
    behaviour = torch.full((mdp.num_actions,), 1.0 / mdp.num_actions) if behaviour is None else behaviour
    if (
        behaviour.shape not in ((mdp.num_actions,), (runs, mdp.num_actions))
        or (behaviour < 0).any()
        or ((behaviour.sum(-1) - 1).abs() > 1e-6).any()
    ):
        raise ConfigError(
            f"behaviour must be a distribution over the {mdp.num_actions} actions, shape "
            f"({mdp.num_actions},) or ({runs}, {mdp.num_actions}) (one per run), got {tuple(behaviour.shape)}"
        )
    behaviour = behaviour.expand(runs, -1)
    generator = torch.Generator().manual_seed(seed)
    starts = torch.nonzero(mdp.nonterminal).squeeze(-1) if mdp.start_states is None else mdp.start_states
    theta = torch.as_tensor(theta0, dtype=torch.get_default_dtype()).expand(runs, features.shape[1]).clone()
    theta.requires_grad_(True)
    state = starts[torch.randint(len(starts), (runs,), generator=generator)]
    max_abs = theta.detach().abs().amax(-1)
    diverged = torch.zeros(runs, dtype=torch.bool)
    diverged_at = torch.full((runs,), -1, dtype=torch.long)
    for step in range(int(num_steps)):
        with torch.no_grad():
            values = theta @ features.t()
            if not bootstrap_terminal:
                values = values.masked_fill(mdp.terminal, 0.0)
            successor = values[:, mdp.next_state]
            backup = (mdp.prob * (mdp.reward + discount * successor)).sum(-1).max(-1).values
            target = backup.gather(1, state.unsqueeze(-1)).squeeze(-1).masked_fill(mdp.terminal[state], 0.0)
        phi = features[state]
        if update == "standard":
            loss = standard_loss((phi * theta).sum(-1), target)
        else:
            loss = averaging_loss(phi, theta, target)
        (grad,) = torch.autograd.grad(loss.sum(), theta)
        with torch.no_grad():
            live = ~diverged
            theta[live] -= step_size[live] * grad[live]
            size = theta.abs().amax(-1)
            max_abs = torch.maximum(max_abs, size)
            blew_up = live & ~(size <= bound)
            diverged |= blew_up
            diverged_at = torch.where(blew_up, step, diverged_at)
            action = torch.multinomial(behaviour, 1, generator=generator).squeeze(-1)
            next_state, _, _ = mdp.sample(state, action, generator=generator)
            restart = starts[torch.randint(len(starts), (runs,), generator=generator)]
            state = torch.where(mdp.terminal[state], restart, next_state)
        if diverged.all():
            break
    return OnlineVIResult(theta.detach(), max_abs, diverged, diverged_at)


def _per_run(value: float | torch.Tensor, runs: int, name: str) -> torch.Tensor:
    """A setting shared by all runs (a number) or one per run (a tensor [runs])."""
    value = torch.as_tensor(value, dtype=torch.get_default_dtype())
    if value.dim() == 0:
        return value.expand(runs)
    if value.shape != (runs,):
        raise ConfigError(
            f"{name} must be a number or a tensor of shape ({runs},) (one per run), got {tuple(value.shape)}"
        )
    return value
