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
        compose_config(["experiment=pendulum_actor_critic", "algo.actor_gradient=model"])
