"""The Gaussian-exploration actor-critic (deck 000 slides 47-52): update rules checked by hand,
the critic's TD(0) fixed point against the exact V^h, the replay form against a hand computation,
and every algorithm through the training app (train, checkpoint, resume, bad input)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from rltorch.algorithms import build_algorithm
from rltorch.approximators import LinearPolicy, LinearV, OneHot
from rltorch.envs.build import build_env, env_info
from rltorch.errors import ConfigError
from rltorch.exploration import EpsilonSchedule, GaussianExploration
from rltorch.objectives import ActorCriticLoss
from rltorch.training import compose_config, train

QUIET = ["logger=quiet", "experiment=smoke"]
ALPHA = 0.1


def fuzzy_actor_critic(rule: str, overrides=()):
    """The online actor-critic on the torch pendulum with 3 x 3 fuzzy actor and critic and plain SGD:
    at a core of the grid h(x) and V(x) are single parameters, so each update can be computed by hand."""
    cfg = compose_config(
        [
            *QUIET,
            "algo=actor_critic",
            f"algo.actor_rule={rule}",
            "algo.optimizer=sgd",
            f"algo.actor_lr={ALPHA}",
            f"algo.critic_lr={ALPHA}",
            "algo.grad_clip=null",
            "actor=fuzzy",
            "actor.num_points=[3,3]",
            "approximator=fuzzy",
            "approximator.num_points=[3,3]",
            *overrides,
        ]
    )
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    return build_algorithm(cfg, env_info(cfg.env, env))


def transition(reward: float, action: float) -> TensorDict:
    """x = (theta 0, thetadot 0) and x' = (0, 8): two cores of the 3 x 3 grid (features 4 and 5)."""
    return TensorDict(
        {
            "observation": torch.tensor([[1.0, 0.0, 0.0]]),
            "action": torch.tensor([[action]]),
            ("next", "observation"): torch.tensor([[1.0, 0.0, 8.0]]),
            ("next", "reward"): torch.tensor([[reward]]),
            ("next", "terminated"): torch.tensor([[False]]),
            ("next", "done"): torch.tensor([[False]]),
        },
        batch_size=[1],
    )


def actor_mean(algorithm) -> float:
    return float(algorithm.actor.module.theta[4, 0])


@pytest.mark.parametrize("reward", [1.5, -1.0])
def test_deck_rule_moves_h_toward_u_when_delta_positive_and_away_when_negative(reward):
    algorithm = fuzzy_actor_critic("deck")
    with torch.no_grad():
        algorithm.actor.module.theta[4, 0] = 0.5
        algorithm.critic.module.theta[5, 0] = 2.0  # V(x') = 2, V(x) = 0
    u = 1.0
    delta = reward + algorithm.gamma * 2.0
    stats = algorithm.update(transition(reward, u))
    assert float(stats["td_error"]) == pytest.approx(abs(delta))
    assert actor_mean(algorithm) == pytest.approx(0.5 + ALPHA * delta * (u - 0.5), abs=1e-6)
    assert float(algorithm.critic.module.theta[4, 0]) == pytest.approx(ALPHA * delta, abs=1e-6)
    moved = actor_mean(algorithm) - 0.5
    assert (moved > 0) == (delta > 0)


def test_cacla_moves_toward_u_by_alpha_when_delta_positive_and_not_at_all_otherwise():
    algorithm = fuzzy_actor_critic("cacla")
    with torch.no_grad():
        algorithm.actor.module.theta[4, 0] = 0.5
    algorithm.update(transition(-0.3, 1.0))  # Delta = -0.3
    assert actor_mean(algorithm) == pytest.approx(0.5, abs=1e-7)
    algorithm.update(transition(3.0, -1.0))  # Delta > 0, however large: one step of size alpha
    assert actor_mean(algorithm) == pytest.approx(0.5 + ALPHA * (-1.0 - 0.5), abs=1e-6)


def test_cacla_var_repeats_ceil_delta_over_sqrt_var_and_tracks_var():
    algorithm = fuzzy_actor_critic("cacla_var")
    with torch.no_grad():
        algorithm.actor.module.theta[4, 0] = 0.5
    u, delta = 1.0, 2.5  # var_0 = 1: ceil(2.5 / 1) = 3 steps
    stats = algorithm.update(transition(delta, u))
    assert float(stats["actor_repeats_mean"]) == 3
    assert actor_mean(algorithm) == pytest.approx(u - (1 - ALPHA) ** 3 * (u - 0.5), abs=1e-6)
    var = (1 - 0.001) * 1.0 + 0.001 * delta**2
    assert float(algorithm.loss.var) == pytest.approx(var, rel=1e-6)
    with torch.no_grad():
        algorithm.critic.module.theta.zero_()
    before = actor_mean(algorithm)
    stats = algorithm.update(transition(-2.0, u))
    assert float(stats["actor_repeats_mean"]) == 0 and actor_mean(algorithm) == pytest.approx(before)
    assert float(algorithm.loss.var) == pytest.approx((1 - 0.001) * var + 0.001 * 4.0, rel=1e-6)
    with torch.no_grad():
        algorithm.critic.module.theta.zero_()
    stats = algorithm.update(transition(0.5, u))  # ceil(0.5 / sqrt(var)) = 1
    assert float(stats["actor_repeats_mean"]) == math.ceil(0.5 / math.sqrt(float(algorithm.loss.var)))


def chain_loss(critic_update: str, gamma: float) -> ActorCriticLoss:
    actor = TensorDictModule(LinearPolicy(OneHot(5), [-1.0], [1.0]), ["observation"], ["action"])
    critic = TensorDictModule(LinearV(OneHot(5)), ["observation"], ["state_value"])
    return ActorCriticLoss(actor, critic, gamma=gamma, critic_update=critic_update)


@pytest.mark.slow
@pytest.mark.parametrize("critic_update", ["standard", "averaging"])
def test_td0_critic_converges_to_the_exact_value_of_the_evaluated_policy(critic_update):
    """A 5-state chain under a fixed stochastic policy: right w.p. 0.7, left w.p. 0.3, reward 1 on
    reaching the terminal right end, -0.1 otherwise. V^h = (I - gamma P)^-1 r, solved exactly."""
    gamma, states = 0.9, 5
    P = torch.zeros(states, states)
    r = torch.zeros(states)
    for s in range(states - 1):
        right, left = s + 1, max(s - 1, 0)
        P[s, right] += 0.7
        P[s, left] += 0.3
        r[s] = 0.7 * (1.0 if right == states - 1 else -0.1) + 0.3 * -0.1
    P[states - 1] = 0.0
    exact = torch.linalg.solve(torch.eye(states) - gamma * P, r)

    loss = chain_loss(critic_update, gamma)
    optimizer = torch.optim.SGD(loss.critic_network.parameters(), lr=0.05)
    generator = torch.Generator().manual_seed(0)
    batch = 512
    for _ in range(3000):
        x = torch.randint(states - 1, (batch,), generator=generator)
        right = torch.rand(batch, generator=generator) < 0.7
        nxt = torch.where(right, x + 1, (x - 1).clamp_min(0))
        reward = torch.where(right & (nxt == states - 1), 1.0, -0.1)
        data = TensorDict(
            {
                "observation": x,
                "action": torch.zeros(batch, 1),
                ("next", "observation"): nxt,
                ("next", "reward"): reward.unsqueeze(-1),
                ("next", "terminated"): (nxt == states - 1).unsqueeze(-1),
                ("next", "done"): (nxt == states - 1).unsqueeze(-1),
            },
            batch_size=[batch],
        )
        out = loss(data)
        optimizer.zero_grad()
        (out["loss_critic"] * (states - 1)).backward()  # each state: alpha times its mean TD error
        optimizer.step()
    learned = loss.critic_network.module.theta[: states - 1, 0].detach()
    assert torch.allclose(learned, exact[: states - 1], atol=0.02), (learned, exact)


def test_td_lambda_with_lambda_zero_is_td0_and_bootstraps_through_truncation_only():
    loss0 = chain_loss("standard", 0.9)
    loss_lambda = chain_loss("standard", 0.9)
    loss_lambda.estimator, loss_lambda.lmbda = "td_lambda", 0.0
    with torch.no_grad():
        for loss in (loss0, loss_lambda):
            loss.critic_network.module.theta.copy_(torch.arange(5.0).unsqueeze(-1))
    x = torch.tensor([[0, 1, 2]])
    data = TensorDict(
        {
            "observation": x,
            "action": torch.zeros(1, 3, 1),
            ("next", "observation"): x + 1,
            ("next", "reward"): torch.ones(1, 3, 1),
            ("next", "terminated"): torch.tensor([[[False], [True], [False]]]),
            ("next", "done"): torch.tensor([[[False], [True], [True]]]),  # step 3 truncated
        },
        batch_size=[1, 3],
    )
    value = loss0.value(x)
    td0 = loss0.targets(data, value)
    assert torch.allclose(td0, torch.tensor([[1 + 0.9 * 1, 1.0, 1 + 0.9 * 3]]))
    assert torch.allclose(loss_lambda.targets(data, value), td0)
    loss_lambda.lmbda = 1.0
    monte_carlo = loss_lambda.targets(data, value)
    assert monte_carlo[0, 0] == pytest.approx(1 + 0.9 * 1.0)  # the return stops at the termination


def test_gaussian_exploration_is_clipped_per_dimension_and_off_when_deterministic():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    module = GaussianExploration([-1.0, -10.0], [1.0, 10.0], EpsilonSchedule("linear", 0.2, 0.1, 100))
    mean = torch.zeros(20000, 2)
    mean[:, 0] = 0.9
    with set_exploration_type(ExplorationType.RANDOM):
        action = module(TensorDict({"action": mean.clone()}, batch_size=[20000]))["action"]
    assert action[:, 0].max() == 1.0 and (action[:, 0] == 1.0).float().mean() == pytest.approx(0.31, abs=0.02)
    assert action[:, 1].abs().max() <= 10.0
    assert action[:, 1].std() == pytest.approx(0.2 * 10.0, rel=0.03)  # sigma as a fraction of the half-range
    module.step(100)
    assert module.sigma == pytest.approx(0.1)
    restored = GaussianExploration([-1.0, -10.0], [1.0, 10.0], EpsilonSchedule("linear", 0.2, 0.1, 100))
    restored.load_state_dict(module.state_dict())
    assert restored.sigma == pytest.approx(0.1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        kept = module(TensorDict({"action": mean.clone()}, batch_size=[20000]))["action"]
    assert torch.equal(kept, mean)


def test_replay_form_matches_a_hand_computation_on_a_tiny_batch():
    """DDPG with RBF critic and actor: the critic loss is mean (Q - y)^2 with
    y = r + gamma (1 - terminated) Q^-(x', h^-(x')) (truncation bootstraps), the first Adam step moves
    every critic parameter by -lr * sign(gradient), then the actor loss is -mean Q(x, h(x))."""
    cfg = compose_config(
        [
            *QUIET,
            "algo=actor_critic_replay",
            "algo.loss=ddpg",
            "actor=rbf",
            "actor.num_centers=[3,3]",
            "actor.init=normal",
            "actor.init_std=0.3",
            "approximator=rbf",
            "approximator.num_centers=[3,3,3]",
            "approximator.init=normal",
            "approximator.init_std=0.5",
        ]
    )
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    generator = torch.Generator().manual_seed(1)
    theta = torch.rand(4, generator=generator) * 6 - 3
    obs = torch.stack([theta.cos(), theta.sin(), torch.rand(4, generator=generator) * 16 - 8], -1)
    next_obs = obs.flip(0)
    data = TensorDict(
        {
            "observation": obs,
            "action": torch.rand(4, 1, generator=generator) * 4 - 2,
            ("next", "observation"): next_obs,
            ("next", "reward"): torch.tensor([[-1.0], [-2.0], [0.5], [-0.3]]),
            ("next", "terminated"): torch.tensor([[False], [True], [False], [False]]),
            ("next", "done"): torch.tensor([[False], [True], [False], [True]]),
        },
        batch_size=[4],
    )
    critic_head = algorithm.critic.module.head
    actor_head = algorithm.actor.module
    w = critic_head.theta.detach().clone().squeeze(-1)
    v = actor_head.theta.detach().clone().squeeze(-1)

    def q(o, u, weights):
        return critic_head.features(torch.cat([o, u], -1)) @ weights

    def h(o, weights):
        return (2 * torch.tanh(actor_head.features(o) @ weights)).unsqueeze(-1)

    with torch.no_grad():
        y = data["next", "reward"].squeeze(-1) + algorithm.gamma * (
            ~data["next", "terminated"].squeeze(-1)
        ) * q(next_obs, h(next_obs, v), w)
        phi = critic_head.features(torch.cat([obs, data["action"]], -1))
        error = phi @ w - y
        critic_grad = 2 * (error.unsqueeze(-1) * phi).mean(0)
    stats = algorithm.update(data)
    assert float(stats["loss_critic"]) == pytest.approx(float(error.pow(2).mean()), rel=1e-5)
    w_new = critic_head.theta.detach().squeeze(-1)
    with torch.no_grad():  # the actor follows the critic just updated (as in TD3 and SB3's DDPG)
        assert float(stats["loss_actor"]) == pytest.approx(float(-q(obs, h(obs, v), w_new).mean()), rel=1e-5)
    step = w_new - w
    lr = float(cfg.algo.critic_lr)
    moved = critic_grad.abs() > 1e-6
    assert torch.allclose(step[moved], -lr * critic_grad.sign()[moved], rtol=1e-3)
    assert not torch.equal(actor_head.theta.detach().squeeze(-1), v)  # the acting actor is the trained one


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        ["algo=actor_critic"],
        ["algo=cacla", "actor=rbf", "approximator=rbf"],
        ["algo=cacla_var", "actor=fuzzy", "approximator=fuzzy", "algo.update=averaging"],
        ["algo=cacla", "algo.estimator=td_lambda", "actor=cmac", "approximator=cmac"],
        ["algo=actor_critic_replay", "algo.updates_per_step=0.25"],
        ["algo=actor_critic_replay", "algo.loss=ddpg", "algo.updates_per_step=0.25"],
    ],
)
def test_every_actor_critic_trains_checkpoints_and_resumes(tmp_path, overrides):
    cfg = compose_config(
        [*QUIET, *overrides, "train.total_steps=512", "eval.every=0", "checkpoint.every=256"]
    )
    run_dir = tmp_path / "run"
    first = train(cfg, run_dir)
    assert first["env_steps"] == 512 and first["updates"] > 0 and not first["diverged"]
    assert first["algo"] == cfg.algo.name and first["actor"] == cfg.actor.name
    (run_dir / "summary.json").unlink()
    longer = compose_config(
        [*QUIET, *overrides, "train.total_steps=768", "eval.every=0", "checkpoint.every=256"]
    )
    resumed = train(longer, run_dir, resume=True)
    assert resumed["env_steps"] == 768 and resumed["segments"] == 2 and resumed["updates"] > first["updates"]


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["algo=actor_critic", "algo.exploration.start=-0.1"], r"algo.exploration.start must be in \[0, 1\]"),
        (["algo=cacla", "algo.actor_lr=0"], "algo.actor_lr must be > 0"),
        (["algo=cacla", "algo.critic_lr=-1e-3"], "algo.critic_lr must be > 0"),
        (["algo=actor_critic_replay", "algo.actor_lr=0"], "algo.actor_lr must be > 0"),
        (
            ["algo=actor_critic", "algo.actor_rule=natural"],
            r"algo.actor_rule='natural' is not one of \['deck'",
        ),
        (["algo=actor_critic_replay", "algo.loss=sac"], r"algo.loss='sac' is not one of \['ddpg', 'td3'\]"),
        (["algo=actor_critic", "env=cleaning_robot"], "algo='actor_critic' needs a continuous"),
        (["algo=actor_critic", "algo.update=averaging"], "critic_update='averaging' needs normalized"),
        (["actor=rbf"], "algo='approx_q' has no actor"),
        (["algo=cacla", "algo.actor_odd=true", "algo.input_norm=true"], "algo.actor_odd mirrors"),
        (["algo=cacla", "algo.critic_optimizer=rmsprop"], r"algo.critic_optimizer='rmsprop' is not one of"),
    ],
)
def test_bad_actor_critic_input_is_one_clear_error(tmp_path, overrides, message):
    cfg = compose_config([*QUIET, *overrides])
    with pytest.raises(ConfigError, match=message):
        train(cfg, tmp_path / "run")


@pytest.mark.parametrize("squash", ["clip", "tanh"])
def test_an_odd_actor_mirrors_every_state_exactly(squash):
    """algo.actor_odd: h(-x) = -h(x) and h(0) = 0 for fuzzy and MLP actors with random parameters."""
    cfg = compose_config(
        [
            "experiment=cartpole_cascade",
            f"algo.actor_squash={squash}",
            "actor.init=normal",
            "actor.init_std=1",
        ]
    )
    algorithm = build_algorithm(cfg, env_info(cfg.env, build_env(cfg.env, num_envs=1, discrete=False)))
    policy = algorithm.actor.module
    assert policy.odd
    x = torch.rand(256, 2) * torch.tensor([0.4, 4.0]) - torch.tensor([0.2, 2.0])
    assert torch.allclose(policy(-x), -policy(x), atol=1e-6)
    assert policy(torch.zeros(1, 2)).abs().max() < 1e-6
    assert (policy(x) - policy(x.flip(0))).abs().max() > 0.1  # not trivially zero
    with pytest.raises(ConfigError, match="actor_odd needs action bounds symmetric"):
        LinearPolicy(OneHot(3), [-1.0], [2.0], odd=True)


def test_actor_output_size_must_match_the_action():
    actor = TensorDictModule(LinearPolicy(OneHot(3), [-1.0, -1.0], [1.0, 1.0]), ["observation"], ["action"])
    critic = TensorDictModule(LinearV(OneHot(3)), ["observation"], ["state_value"])
    loss = ActorCriticLoss(actor, critic, gamma=0.9)
    data = TensorDict(
        {
            "observation": torch.tensor([0, 1]),
            "action": torch.zeros(2, 1),
            ("next", "observation"): torch.tensor([1, 2]),
            ("next", "reward"): torch.zeros(2, 1),
            ("next", "terminated"): torch.zeros(2, 1, dtype=torch.bool),
            ("next", "done"): torch.zeros(2, 1, dtype=torch.bool),
        },
        batch_size=[2],
    )
    with pytest.raises(ConfigError, match="actor outputs 2 action values but the action has 1"):
        loss(data)


def test_an_algorithm_key_of_another_algorithm_fails_at_composition():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException) as error:
        compose_config(["algo=cacla", "algo.batch_size=64"])
    assert error.value.__cause__.full_key == "algo.batch_size"
    with pytest.raises(Exception, match="Available options in 'algo'") as unknown:
        compose_config(["algo=ppo"])
    assert "actor_critic" in str(unknown.value)


@pytest.mark.slow
def test_actor_critic_tensorboard_tags_and_critic_actor_surfaces(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rltorch.training import load_run, surface_figure

    cfg = compose_config(["experiment=smoke", "logger.progress=false", "algo=cacla_var"])
    train(cfg, tmp_path / "run")
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    tags = events.Tags()
    for tag in (
        "losses/loss_critic",
        "losses/loss_actor",
        "values/td_error",
        "values/value_mean",
        "values/actor_repeats_mean",
        "charts/sigma",
        "diagnostics/param_norm_actor",
        "diagnostics/param_norm_critic",
        "diagnostics/grad_norm_actor",
        "eval/return_mean",
        "train/episode_return",
    ):
        assert tag in tags["scalars"], tag
    assert "surfaces/value_policy" in tags["images"] and "eval/video" in tags["images"]
    assert any(t.startswith("params/actor") for t in tags["histograms"])
    _, parts = load_run(tmp_path / "run")
    figure = surface_figure(parts, title="critic V(x) and actor h(x)")
    assert figure is not None and len(figure.axes) >= 2
    titles = [axis.get_title() for axis in figure.axes]
    assert "critic V(x)" in titles and "actor h(x)" in titles


def _ddpg_parts():
    cfg = compose_config([*QUIET, "algo=actor_critic_replay", "algo.loss=ddpg", "algo.gamma=0.9"])
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    return cfg, env_info(cfg.env, env)


def _random_transitions(batch: int = 32) -> TensorDict:
    generator = torch.Generator().manual_seed(3)
    theta = torch.rand(batch, generator=generator) * 6 - 3
    obs = torch.stack([theta.cos(), theta.sin(), torch.rand(batch, generator=generator) * 16 - 8], -1)
    return TensorDict(
        {
            "observation": obs,
            "action": torch.rand(batch, 1, generator=generator) * 4 - 2,
            ("next", "observation"): obs.roll(1, 0),
            ("next", "reward"): -torch.rand(batch, 1, generator=generator),
            ("next", "terminated"): torch.rand(batch, 1, generator=generator) < 0.2,
            ("next", "done"): torch.rand(batch, 1, generator=generator) < 0.4,
        },
        batch_size=[batch],
    )


def test_deterministic_loss_equals_torchrl_ddpg_loss():
    """Our DDPG losses (direct network calls) against TorchRL's DDPGLoss on the same networks."""
    from torchrl.objectives import DDPGLoss

    cfg, info = _ddpg_parts()
    algorithm = build_algorithm(cfg, info)
    theirs = DDPGLoss(
        algorithm.actor, algorithm.critic, delay_actor=True, delay_value=True, loss_function="l2"
    )
    theirs.make_value_estimator("td0", gamma=0.9)
    with torch.no_grad():  # both losses' targets are copies of the initial networks: move the online ones
        for parameter in [*algorithm.actor.parameters(), *algorithm.critic.parameters()]:
            parameter.add_(0.05 * torch.randn_like(parameter))
    data = _random_transitions()
    mine_critic, meta = algorithm.loss.loss_critic(data.clone())
    their_critic, their_meta = theirs.loss_value(data.clone())
    assert float(mine_critic) == pytest.approx(float(their_critic), rel=1e-6)
    assert torch.allclose(meta["target_value"].squeeze(-1), their_meta["target_value"].squeeze(-1), atol=1e-6)
    their_actor, _ = theirs.loss_actor(data.clone())
    assert float(algorithm.loss.loss_actor(data.clone())) == pytest.approx(float(their_actor), rel=1e-6)


def test_td3_target_is_the_smoothed_minimum_of_the_twin_targets():
    cfg = compose_config([*QUIET, "algo=actor_critic_replay", "algo.loss=td3", "algo.policy_noise=0"])
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    loss = algorithm.loss
    assert len(loss.critics) == 2
    assert not torch.equal(loss.critics[0].head.theta, loss.critics[1].head.theta)  # independent twins
    data = _random_transitions()
    with torch.no_grad():
        next_obs = data["next", "observation"]
        next_u = loss.target_actor(next_obs)
        q = torch.minimum(loss.target_critics[0](next_obs, next_u), loss.target_critics[1](next_obs, next_u))
        expected = data["next", "reward"] + algorithm.gamma * (~data["next", "terminated"]) * q
    assert torch.allclose(loss.targets(data), expected)
    smoothed = compose_config(
        [*QUIET, "algo=actor_critic_replay", "algo.policy_noise=0.2", "algo.noise_clip=0.5"]
    )
    noisy = build_algorithm(smoothed, env_info(smoothed.env, env)).loss
    assert not torch.allclose(noisy.targets(data), noisy.targets(data))  # smoothing noise on u'


@pytest.mark.parametrize(
    ("loss", "delay", "expected"), [("ddpg", None, 1), ("td3", None, 2), ("ddpg", 3, 3), ("td3", 1, 1)]
)
def test_the_actor_and_targets_move_every_policy_delay_critic_updates(loss, delay, expected):
    """``algo.policy_delay`` (TD3's delayed actor; null: 2 under td3, 1 under ddpg, as each paper has
    it): every critic update steps the critic, every ``policy_delay``-th one the actor and the targets."""
    overrides = [*QUIET, "algo=actor_critic_replay", f"algo.loss={loss}", "algo.policy_noise=0"]
    cfg = compose_config(overrides if delay is None else [*overrides, f"algo.policy_delay={delay}"])
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    data = _random_transitions()
    moved = []
    for _ in range(2 * expected):
        actor = [p.clone() for p in algorithm.loss.actor_parameters()]
        target = [p.clone() for p in algorithm.loss.target_actor.parameters()]
        critic = [p.clone() for p in algorithm.loss.critic_parameters()]
        stats = algorithm.update(data)
        changed = lambda old, new: any(not torch.equal(a, b) for a, b in zip(old, new))  # noqa: E731
        assert changed(critic, algorithm.loss.critic_parameters())
        moved.append(
            (
                changed(actor, algorithm.loss.actor_parameters()),
                changed(target, algorithm.loss.target_actor.parameters()),
                "loss_actor" in stats,
            )
        )
    assert moved == [(True,) * 3 if (i + 1) % expected == 0 else (False,) * 3 for i in range(2 * expected)]


def test_target_clip_and_action_penalty():
    cfg, info = _ddpg_parts()
    clipped = compose_config(
        [
            *QUIET,
            "algo=actor_critic_replay",
            "algo.loss=ddpg",
            "algo.gamma=0.9",
            "algo.target_low=-0.5",
            "algo.target_high=0",
            "algo.action_l2=2",
        ]
    )
    plain, penalised = build_algorithm(cfg, info), build_algorithm(clipped, info)
    penalised.load_state_dict(plain.state_dict())
    data = _random_transitions()
    y = penalised.loss.targets(data)
    assert torch.equal(y, plain.loss.targets(data).clamp(-0.5, 0.0))
    with torch.no_grad():
        u = plain.actor.module(data["observation"])
        penalty = 2.0 * (u / 2.0).square().mean()  # the pendulum's action half-range is 2
    assert float(penalised.loss.loss_actor(data)) == pytest.approx(
        float(plain.loss.loss_actor(data) + penalty), rel=1e-6
    )


def test_polyak_update_moves_every_target_by_tau():
    cfg, info = _ddpg_parts()
    algorithm = build_algorithm(cfg, info)
    loss = algorithm.loss
    before = {k: v.clone() for k, v in loss.state_dict().items() if k.startswith("target_")}
    with torch.no_grad():
        for parameter in [*loss.actor.parameters(), *loss.critics.parameters()]:
            parameter.add_(1.0)
    loss.update_targets(0.1)
    after = {k: v for k, v in loss.state_dict().items() if k.startswith("target_")}
    online = {
        k.removeprefix("target_"): v for k, v in loss.state_dict().items() if not k.startswith("target_")
    }
    assert len(after) >= 4
    for key, value in after.items():
        source = online[key.removeprefix("target_").replace("critics", "critics", 1)]
        assert torch.allclose(value, 0.9 * before[key] + 0.1 * source), key


def test_foreach_soft_update_equals_torchrl_soft_update():
    """approx_q's fused Polyak step against TorchRL's SoftUpdate on the same loss."""
    from torchrl.objectives import SoftUpdate

    from rltorch.algorithms.approx_q import build_loss
    from rltorch.objectives.updaters import ForeachSoftUpdate

    cfg = compose_config([*QUIET, "algo=approx_q"])
    env = build_env(cfg.env, num_envs=1, seed=0)
    info = env_info(cfg.env, env)
    fused, reference = build_algorithm(cfg, info), build_algorithm(cfg, info)
    reference.load_state_dict(fused.state_dict())
    mine = ForeachSoftUpdate(fused.loss, tau=0.1)
    theirs = SoftUpdate(reference.loss, tau=0.1)
    for algorithm in (fused, reference):
        with torch.no_grad():
            for parameter in algorithm.loss.parameters():
                parameter.add_(1.0)
    for _ in range(3):
        mine.step()
        theirs.step()
    targets = {k: v for k, v in fused.loss.state_dict().items() if "target" in k}
    expected = {k: v for k, v in reference.loss.state_dict().items() if "target" in k}
    assert targets.keys() == expected.keys() and len(targets) >= 2
    for key in targets:
        assert torch.allclose(targets[key], expected[key]), key
    initial = {k: v for k, v in build_algorithm(cfg, info).loss.state_dict().items() if "target" in k}
    assert any(not torch.allclose(targets[k], initial[k]) for k in targets)  # the targets did move
    assert build_loss is not None


@pytest.mark.slow
def test_short_batched_cacla_run_on_the_torch_pendulum_beats_a_random_policy_by_far(tmp_path):
    """The preset (15 x 15 fuzzy actor and critic, 1024 copies): a random policy scores about -1,300;
    within 0.5M env steps (a few seconds) the greedy actor gets past -400."""
    cfg = compose_config(
        [
            "experiment=pendulum_actor_critic",
            "logger=quiet",
            "train.total_steps=512000",
            "eval.every=51200",
            "eval.episodes=10",
            "train.stop_return=-300",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    returns = [h["return_mean"] for h in summary["eval_history"]]
    assert returns[0] < -1000
    assert max(returns) > -400, returns
    assert not summary["diverged"]


def test_the_single_member_head_and_the_tanh_squash_are_the_ensemble_forms_bit_for_bit():
    """phi @ theta is the product the ensemble form (phi.unsqueeze(-2) @ theta).squeeze(-2) folds
    to, and mid + half * tanh(z) from buffers is the squash computed from the bounds each call."""
    from rltorch.approximators.features import MLPFeatures

    torch.manual_seed(0)
    policy = LinearPolicy(MLPFeatures(3, (64, 64)), [-2.0, -1.0], [2.0, 3.0], squash="tanh", init="normal")
    x = torch.randn(256, 3)
    phi = policy.features(x)
    assert torch.equal(policy.head(phi), (phi.unsqueeze(-2) @ policy.theta).squeeze(-2))
    z = policy.head(phi)
    low, high = policy.action_low, policy.action_high
    assert torch.equal(policy.unclipped(x), (high + low) / 2 + (high - low) / 2 * torch.tanh(z))
    assert "action_mid" not in policy.state_dict()  # checkpoints unchanged


def test_the_critic_can_have_its_own_optimizer():
    """algo.critic_optimizer=sgd: plain SGD on the critic (the averaging rule's convex step) while the
    actor keeps algo.optimizer's Adam; null (the default) is algo.optimizer for both."""

    def optimizers(*overrides):
        cfg = compose_config(["experiment=muscle_arm_averaging_critic", *overrides])
        algorithm = build_algorithm(cfg, env_info(cfg.env, build_env(cfg.env, num_envs=1, discrete=False)))
        return type(algorithm.critic_optimizer), type(algorithm.actor_optimizer)

    assert optimizers() == (torch.optim.Adam, torch.optim.Adam)
    assert optimizers("algo.critic_optimizer=sgd", "algo.critic_lr=1.0") == (
        torch.optim.SGD,
        torch.optim.Adam,
    )


def test_a_learning_rate_schedule_scales_every_rate_of_the_learner_and_a_bad_one_is_one_error(tmp_path):
    """algo.lr_schedule: f(k / S) = 1 + (end - 1) k / S (linear) or end + (1 - end)(1 + cos(pi k / S)) / 2
    (cosine), S = train.total_steps by default, applied to every group of the actor's and the critic's
    optimizers before the updates on the batch that brought the run to env step k."""
    from rltorch.algorithms.optim import LearningRateSchedule
    from rltorch.training import load_run

    linear, cosine = LearningRateSchedule("linear", 0.2, 1000), LearningRateSchedule("cosine", 0.2, 1000)
    for k, lin, cos in [(0, 1.0, 1.0), (250, 0.8, 0.2 + 0.8 * (1 + math.sqrt(0.5)) / 2), (500, 0.6, 0.6)]:
        assert linear.factor(k) == pytest.approx(lin) and cosine.factor(k) == pytest.approx(cos)
    assert linear.factor(1000) == linear.factor(5000) == pytest.approx(0.2) == cosine.factor(5000)

    overrides = ["algo=cacla", "env=pendulum", "logger=quiet", "eval.every=0", "algo.actor_lr=0.5"]
    overrides += [
        "algo.critic_lr=0.25",
        "algo.frames_per_batch=64",
        "env.num_envs=16",
        "train.total_steps=384",
    ]
    cfg = compose_config([*overrides, "algo.lr_schedule.schedule=linear", "algo.lr_schedule.end=0.5"])
    train(cfg, tmp_path / "run")
    _, parts = load_run(tmp_path / "run")
    factor = 1 - 0.5 * 384 / 384
    rates = {name: [g["lr"] for g in opt.param_groups] for name, opt in parts.algorithm.optimizers().items()}
    assert rates == {"actor": [pytest.approx(0.5 * factor)], "critic": [pytest.approx(0.25 * factor)]}
    cfg = compose_config([*overrides, "algo.lr_schedule.schedule=cosine", "algo.lr_schedule.steps=768"])
    train(cfg, tmp_path / "half")
    _, parts = load_run(tmp_path / "half")
    assert parts.algorithm.actor_optimizer.param_groups[0]["lr"] == pytest.approx(0.25)  # f(1/2) = 1/2
    for bad, key in [
        ("algo.lr_schedule.schedule=step", "algo.lr_schedule.schedule"),
        ("algo.lr_schedule.end=2", "algo.lr_schedule.end"),
    ]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            train(compose_config([*overrides, bad]), tmp_path / bad.split("=")[0])


@pytest.mark.parametrize("loss", ["ddpg", "td3"])
def test_the_averaging_critic_pulls_each_head_entry_toward_the_targets_that_weight_it(loss):
    """algo.update=averaging on the replay form: dL/dtheta_i = -mean_b w_bi (y_b - theta_i) (deck 001's
    averaging rule, one per critic), no gradient for a frozen trunk, and Q(x, u) = w^T theta reported."""
    cfg = compose_config(
        [
            *QUIET,
            "algo=actor_critic_replay",
            f"algo.loss={loss}",
            "algo.policy_noise=0",
            "algo.gamma=0.9",
            "algo.update=averaging",
            "algo.trunk=frozen",
            "approximator=averaging_mlp",
        ]
    )
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    with torch.no_grad():
        for critic in algorithm.loss.critics:
            critic.head.theta.uniform_(-2.0, 0.0)
    data = _random_transitions()
    y = algorithm.loss.targets(data).squeeze(-1)
    value, meta = algorithm.loss.loss_critic(data)
    value.backward()
    x = torch.cat([data["observation"], data["action"]], -1)
    for critic in algorithm.loss.critics:
        with torch.no_grad():
            w = critic.head.features(x)
            theta = critic.head.theta.squeeze(-1)
        assert torch.allclose(w.sum(-1), torch.ones(len(w))) and bool((w >= 0).all())
        expected = -(w * (y.unsqueeze(-1) - theta)).mean(0)
        assert torch.allclose(critic.head.theta.grad.squeeze(-1), expected, atol=1e-7)
        trunk = [p for name, p in critic.named_parameters() if not name.endswith("theta")]
        assert trunk and all(p.grad is None for p in trunk)
    first = algorithm.loss.critics[0]
    with torch.no_grad():
        assert torch.allclose(meta["pred_value"], first(data["observation"], data["action"]), atol=1e-6)
    assert len(algorithm.loss.critics) == (2 if loss == "td3" else 1)


def test_the_averaging_critic_refuses_features_that_are_not_normalized():
    cfg = compose_config([*QUIET, "algo=actor_critic_replay", "algo.update=averaging", "approximator=mlp"])
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    with pytest.raises(ConfigError, match=r"algo.update=averaging needs normalized .*averaging_mlp") as error:
        build_algorithm(cfg, env_info(cfg.env, env))
    assert "\n" not in str(error.value)


def test_the_averaging_critics_standard_trunk_follows_the_td_loss_with_the_head_held():
    """algo.trunk=standard: the head's gradient is the averaging rule's alone, the trunk's that of
    mean (w^T theta - y)^2 with theta held fixed."""
    overrides = [*QUIET, "algo=actor_critic_replay", "algo.loss=ddpg", "algo.update=averaging"]
    cfg = compose_config([*overrides, "algo.trunk=standard", "approximator=averaging_mlp"])
    env = build_env(cfg.env, num_envs=1, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    critic = algorithm.loss.critics[0]
    with torch.no_grad():
        critic.head.theta.uniform_(-2.0, 0.0)
    data = _random_transitions()
    y = algorithm.loss.targets(data)
    algorithm.loss.loss_critic(data)[0].backward()
    x = torch.cat([data["observation"], data["action"]], -1)
    trunk = [p for name, p in critic.named_parameters() if not name.endswith("theta")]
    with torch.no_grad():
        w = critic.head.features(x)
        theta = critic.head.theta.squeeze(-1)
        expected_head = -(w * (y - theta)).mean(0)
    assert torch.allclose(critic.head.theta.grad.squeeze(-1), expected_head, atol=1e-7)
    expected_trunk = torch.autograd.grad(
        ((critic.head.features(x) @ theta).unsqueeze(-1) - y).square().mean(), trunk
    )
    for parameter, expected in zip(trunk, expected_trunk, strict=True):
        assert torch.allclose(parameter.grad, expected, atol=1e-7)


def test_the_prototype_critic_refuses_the_schedules_only_q_learning_runs():
    overrides = [*QUIET, "algo=actor_critic_replay", "algo.update=averaging", "approximator=prototype_rbf"]
    env = None
    for extra in ("approximator.trunk_updates=100", "approximator.temperature_end=0.1"):
        cfg = compose_config([*overrides, extra])
        env = env or build_env(cfg.env, num_envs=1, seed=0, discrete=False)
        with pytest.raises(
            ConfigError, match=r"trunk_updates and approximator.temperature_end are schedules"
        ):
            build_algorithm(cfg, env_info(cfg.env, env))
    cfg = compose_config([*overrides, "approximator.load_balance=0.03"])
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    value, _ = algorithm.loss.loss_critic(_random_transitions())
    assert torch.isfinite(value)
