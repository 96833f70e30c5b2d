"""The model-based actor gradient (SVG(1), ``algo.actor_gradient=model``): through the exact model of the
torch pendulum it is the value gradient d/du [s r + gamma V(f(x, u))] computed independently (the env's
own step, central differences in float64), the actor's step is that gradient carried through u = h(x)
only, and the option is refused where it cannot work."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from rltorch.envs import TorchPendulumEnv
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train
from rltorch.training.parts import build_parts

ON_TORCH_PENDULUM = [
    "env=pendulum",
    "env.num_envs=2",
    "algo.frames_per_batch=8",
    "model=exact",
    "model.dyna_ratio=0",
    "algo.actor_gradient=model",
    "logger=quiet",
]
LEARNERS = {
    "ddpg": ["experiment=pendulum_actor_critic_replay", "algo.loss=ddpg"],
    "td3": ["experiment=pendulum_actor_critic_replay", "algo.loss=td3"],
    "sac": ["experiment=pendulum_sac"],
}


def pendulum_states(count: int, seed: int) -> torch.Tensor:
    """theta in (-3, 3), thetadot in (-6, 6): one step never reaches the speed clamp (|thetadot'| < 7.1)."""
    generator = torch.Generator().manual_seed(seed)
    return (torch.rand(count, 2, generator=generator, dtype=torch.float64) * 2 - 1) * torch.tensor(
        [3.0, 6.0], dtype=torch.float64
    )


@pytest.fixture
def float64():
    """Networks built in float64 (their feature maps compute in the default dtype; ``.double()`` moves
    the input scalings' buffers)."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


@pytest.mark.parametrize("learner", sorted(LEARNERS))
def test_the_model_gradient_is_the_value_gradient_through_the_exact_model(learner, float64):
    """Q_f(z, u) = 0.1 r + gamma V(z') with (x', r) from TorchPendulumEnv.dynamics itself: the
    lookahead's value and its dQ_f/du (autograd) match the independent formula and its central
    differences (h = 1e-6, float64) to 1e-7; the actor's parameter gradient is -mean dQ_f/du du/dvartheta,
    the critics and the actor inside V get none; and dQ_f/du is not the critic's dQ/du."""
    parts = build_parts(compose_config([*LEARNERS[learner], *ON_TORCH_PENDULUM]), env_seed=0)
    algorithm = parts.algorithm.double()
    loss, lookahead = algorithm.loss, algorithm.loss.lookahead
    assert lookahead is not None and lookahead.reward_scale == algorithm.reward_scale
    space, env = TorchPendulumEnv.state_space(), TorchPendulumEnv(batch_size=1)
    value = loss.state_value if learner != "sac" else loss.soft_value

    def independent(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        torch.manual_seed(7)  # SAC's V draws u' ~ pi(.|z'): the same draw in every evaluation
        next_state, reward = env.dynamics(space.from_observation(z), u)
        return algorithm.reward_scale * reward + algorithm.gamma * value(space.to_observation(next_state))

    def lookahead_value(z, u):
        torch.manual_seed(7)
        return lookahead(z, u)

    z = space.to_observation(pendulum_states(64, 1))
    u = torch.rand(64, 1, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 3.6 - 1.8
    u.requires_grad_(True)
    q = lookahead_value(z, u)
    assert torch.allclose(q, independent(z, u), rtol=0, atol=1e-10)
    (dq_du,) = torch.autograd.grad(q.sum(), u)
    step = 1e-6
    with torch.no_grad():
        central = (independent(z, u + step) - independent(z, u - step)) / (2 * step)
    assert torch.allclose(dq_du, central, rtol=0, atol=1e-7), (dq_du - central).abs().max()
    critic_q = loss.critics[0](z, u)
    (critic_du,) = torch.autograd.grad(critic_q.sum(), u)
    assert torch.nn.functional.cosine_similarity(dq_du.T, critic_du.T).item() < 0.99

    data = TensorDict({"observation": z}, batch_size=[z.shape[0]])
    algorithm.zero_grad(set_to_none=True)
    torch.manual_seed(3)
    sample = loss.actor.rsample(z) if learner == "sac" else None
    torch.manual_seed(7)
    if learner == "sac":
        actor_loss, _ = loss.loss_actor(data, loss.alpha, sample)
        actor_loss = actor_loss - (loss.alpha * sample[1]).mean()  # the entropy term's own gradient aside
        action = sample[0]
    else:
        actor_loss = loss.loss_actor(data)
        action = loss.actor(z)
    actor_loss.backward()
    parameters = loss.actor_parameters()
    torch.manual_seed(3)
    if learner == "sac":
        action = loss.actor.rsample(z)[0]
    leaf = action.detach().requires_grad_(True)
    (gradient_at_u,) = torch.autograd.grad(lookahead_value(z, leaf).sum(), leaf)
    expected = torch.autograd.grad(action, parameters, grad_outputs=-gradient_at_u / z.shape[0])
    for parameter, want in zip(parameters, expected, strict=True):
        assert torch.allclose(parameter.grad, want, rtol=1e-9, atol=1e-12)
    assert all(p.grad is None for p in loss.critic_parameters())


BASE = ["experiment=pendulum_actor_critic_replay", "env=pendulum", "logger=quiet"]


def test_the_critic_gradient_stays_the_default():
    """Without the option the actor reads the critic: no lookahead, even with a model."""
    plain = build_parts(compose_config([*BASE, "model=exact"]), env_seed=0).algorithm
    assert plain.actor_gradient == "critic" and plain.loss.lookahead is None


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["algo.actor_gradient=model"],
            r"algo.actor_gradient=model \(algo=actor_critic_replay\) needs a model",
        ),
        (["algo.actor_gradient=banana"], r"algo.actor_gradient='banana' is not one of \['critic', 'model'\]"),
        (["env=cartpole", "model=exact", "algo.actor_gradient=model"], r"env 'cartpole' terminates"),
        (
            ["env=maze", "model=local_linear", "algo.actor_gradient=model"],
            r"needs a continuous \(bounded\) action space; env 'maze'",
        ),
    ],
)
def test_the_model_gradient_where_it_cannot_work_is_one_clear_error(tmp_path, overrides, message):
    """Without a model, on a terminating or a discrete-action env, or a bad choice: one ConfigError
    before any run directory."""
    with pytest.raises(ConfigError, match=message):
        train(compose_config([*BASE, *overrides]), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_the_option_exists_only_for_the_actor_critics_moved_along_dq_du():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="actor_gradient"):
        compose_config(["algo=approx_q", "algo.actor_gradient=model"])
    with pytest.raises(ConfigCompositionException, match="actor_gradient"):
        compose_config(["experiment=pendulum_actor_critic", "algo=nac", "algo.actor_gradient=model"])


ONLINE = ["experiment=pendulum_actor_critic", "env=pendulum", "env.num_envs=4", "algo.frames_per_batch=16"]
ONLINE += ["logger=quiet", "algo.actor_gradient=model", "model.dyna_ratio=0"]


def test_the_online_actor_critic_climbs_the_value_gradient_through_the_exact_model(float64):
    """algo=actor_critic with algo.actor_gradient=model: L_actor = -mean Q_f(x, h(x)) with
    Q_f = s r + gamma V(x') and (x', r) from TorchPendulumEnv.dynamics itself, so the actor's gradient
    is -mean dQ_f/du dh/dvartheta of that independent formula at u = h(x); the critic gets none (its
    TD step is the rule's), and the CACLA rule is not what moves the actor."""
    algorithm = build_parts(compose_config([*ONLINE, "model=exact"]), env_seed=0).algorithm.double()
    loss = algorithm.loss
    assert loss.lookahead is not None and loss.lookahead.reward_scale == algorithm.reward_scale
    generator = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for parameter in [*algorithm.actor.parameters(), *algorithm.critic.parameters()]:
            parameter.copy_(torch.randn(parameter.shape, generator=generator, dtype=torch.float64))
    space, env = TorchPendulumEnv.state_space(), TorchPendulumEnv(batch_size=1)

    def independent(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        next_state, reward = env.dynamics(space.from_observation(z), u)
        return algorithm.reward_scale * reward + algorithm.gamma * algorithm.critic.module(
            space.to_observation(next_state)
        )

    z = space.to_observation(pendulum_states(64, 4))
    action = algorithm.actor.module(z)
    assert torch.allclose(loss.lookahead(z, action), independent(z, action), rtol=0, atol=1e-10)
    algorithm.zero_grad(set_to_none=True)
    loss.model_actor_loss(z, z).backward()
    leaf = action.detach().requires_grad_(True)
    (gradient_at_u,) = torch.autograd.grad(independent(z, leaf).sum(), leaf)
    parameters = list(algorithm.actor.parameters())
    expected = torch.autograd.grad(action, parameters, grad_outputs=-gradient_at_u / z.shape[0])
    assert any(want.abs().max() > 1e-3 for want in expected)
    for parameter, want in zip(parameters, expected, strict=True):
        assert torch.allclose(parameter.grad, want, rtol=1e-9, atol=1e-12)
    assert all(p.grad is None for p in algorithm.critic.parameters())
    rule = loss.actor_loss(z, action + 0.1, torch.ones(64, dtype=torch.float64))
    (rule_gradient,) = torch.autograd.grad(rule, parameters[0])
    assert not torch.allclose(rule_gradient, parameters[0].grad)


@pytest.mark.parametrize("model", ["local_linear", "mlp_ensemble"])
def test_an_online_run_learns_its_model_from_each_batch_and_takes_the_model_gradient(tmp_path, model):
    """The online batch ([copies, steps], TD(lambda)) trains the learned model (flattened); the run logs
    the model's held-out one-step errors (logger=csv) and ends without diverging."""
    overrides = [*ONLINE, f"model={model}", "train.total_steps=512", "eval.every=0", "logger=csv"]
    summary = train(compose_config([*overrides, "logger.scalars_every=128"]), tmp_path / "run")
    assert summary["env_steps"] == 512 and not summary["diverged"]
    scalars = tmp_path / "run" / "csv" / "scalars" / "model"
    for name in ("observation_rmse", "reward_rmse"):
        rows = [line.split(",") for line in (scalars / f"{name}.csv").read_text().split()]
        assert len(rows) >= 2 and all(0 <= float(value) < 1e3 for _, value in rows), rows


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["model=exact", "model.dyna_ratio=0.5"],
            r"or the online actor-critic with the model gradient alone",
        ),
        (["model=exact", "algo.actor_rule=cacla_var"], r"algo.actor_rule=cacla_var repeats"),
    ],
)
def test_an_online_learner_takes_the_model_gradient_alone(tmp_path, overrides, message):
    """Imagined transitions need a replay buffer; CACLA+Var's repeated rule steps and the model gradient
    exclude each other: one ConfigError each."""
    with pytest.raises(ConfigError, match=message):
        train(compose_config([*ONLINE, *overrides]), tmp_path / "run")
