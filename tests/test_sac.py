"""Soft actor-critic (``algo=sac``): the losses against TorchRL's ``SACLoss``, the tanh change of
variables, the temperature's direction, config errors, exact resume, and a short learning run."""

from __future__ import annotations

import io
import math
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution
from torchrl.envs.utils import ExplorationType, set_exploration_type

from rltorch.algorithms import build_algorithm
from rltorch.envs.build import build_env, env_info
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train

QUIET = ["logger=quiet", "experiment=smoke", "algo=sac"]


def sac_parts(overrides=(), unit_box: bool = False):
    cfg = compose_config([*QUIET, "env=gym_pendulum", "algo.gamma=0.9", *overrides])
    info = env_info(cfg.env, build_env(cfg.env, num_envs=1, seed=0, discrete=False))
    if unit_box:  # TorchRL's TanhNormal scores the action in its own range: the same as ours on [-1, 1]
        info = replace(info, action_low=-torch.ones(1), action_high=torch.ones(1))
    return cfg, info


def random_transitions(batch: int = 64, action_bound: float = 2.0) -> TensorDict:
    generator = torch.Generator().manual_seed(3)
    theta = torch.rand(batch, generator=generator) * 6 - 3
    obs = torch.stack([theta.cos(), theta.sin(), torch.rand(batch, generator=generator) * 16 - 8], -1)
    return TensorDict(
        {
            "observation": obs,
            "action": (torch.rand(batch, 1, generator=generator) * 2 - 1) * action_bound,
            ("next", "observation"): obs.roll(1, 0),
            ("next", "reward"): -torch.rand(batch, 1, generator=generator),
            ("next", "terminated"): torch.rand(batch, 1, generator=generator) < 0.2,
            ("next", "done"): torch.rand(batch, 1, generator=generator) < 0.4,
        },
        batch_size=[batch],
    )


def torchrl_sac_loss(algorithm):
    """TorchRL's SACLoss on the algorithm's own actor (as loc, scale of a TanhNormal) and critics."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor, TanhNormal
    from torchrl.objectives import SACLoss

    policy = algorithm.loss.actor

    class LocScale(torch.nn.Module):
        def forward(self, x):
            mu, log_std = policy.moments(x)
            return mu, log_std.exp()

    actor = ProbabilisticActor(
        TensorDictModule(LocScale(), ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0, "tanh_loc": False},
    )
    loss = SACLoss(
        actor,
        algorithm.critics,
        num_qvalue_nets=len(algorithm.critics),
        loss_function="l2",
        alpha_init=float(algorithm.loss.alpha),
        target_entropy=float(algorithm.loss.target_entropy),
    )
    loss.make_value_estimator("td0", gamma=algorithm.gamma)
    return loss


def test_losses_equal_torchrl_sac_loss():
    """Critic, actor and temperature losses against TorchRL's SACLoss: same networks, batch and noise."""
    cfg, info = sac_parts(["algo.init_alpha=0.3", "algo.target_entropy=-0.7"], unit_box=True)
    algorithm = build_algorithm(cfg, info)
    mine = algorithm.loss
    with torch.no_grad():  # online networks away from the targets, then SACLoss's copies of them
        for parameter in [*mine.actor.parameters(), *mine.critics.parameters()]:
            parameter.add_(0.05 * torch.randn_like(parameter))
    theirs = torchrl_sac_loss(algorithm)
    targets = theirs.target_qvalue_network_params.flatten_keys()
    with torch.no_grad():
        for key, value in targets.items():
            value.copy_(
                torch.stack(
                    [critic.state_dict()[key.removeprefix("module.")] for critic in mine.target_critics]
                )
            )
    assert len(targets.keys()) > 0
    assert not torch.equal(mine.critics[1].head.theta, mine.target_critics[1].head.theta)
    data = random_transitions(action_bound=1.0)
    alpha = mine.alpha
    assert float(theirs._alpha) == pytest.approx(0.3, rel=1e-6)

    torch.manual_seed(7)
    mine_critic, meta = mine.loss_critic(data.clone(), alpha)
    torch.manual_seed(7)
    their_critic, _ = theirs.qvalue_v2_loss(data.clone())
    assert float(mine_critic) == pytest.approx(float(their_critic), rel=1e-5)

    torch.manual_seed(8)
    mine_actor, log_prob = mine.loss_actor(data.clone(), alpha)
    torch.manual_seed(8)
    their_actor, their_meta = theirs.actor_loss(data.clone())
    assert float(mine_actor) == pytest.approx(float(their_actor), rel=1e-5)
    assert torch.allclose(log_prob.squeeze(-1), their_meta["log_prob"], atol=1e-5)
    mine_alpha = mine.loss_alpha(log_prob)
    their_alpha = theirs._alpha_loss(their_meta["log_prob"]).mean()
    assert float(mine_alpha) == pytest.approx(float(their_alpha), rel=1e-5)
    assert float(mine_critic) > 0 and abs(float(mine_alpha)) > 1e-3  # not trivially equal


def test_tanh_log_prob_is_the_change_of_variables():
    """log pi(a|x) = log N(z) - sum log(1 - tanh(z)^2) of a = tanh(z) = (u - mid) / half: torch's
    TransformedDistribution on [-1, 1], and on the pendulum's [-2, 2] plus sum log half."""
    cfg, info = sac_parts(["actor.init_std=0.5"])
    actor = build_algorithm(cfg, info).loss.actor
    x = random_transitions(256)["observation"]
    with torch.no_grad():
        u, log_prob = actor.rsample(x)
        mu, log_std = actor.moments(x)
    base = Normal(mu, log_std.exp())
    unit = TransformedDistribution(base, [TanhTransform()])
    scaled = TransformedDistribution(base, [TanhTransform(), AffineTransform(0.0, 2.0)])
    a = u / 2.0
    inside = a.abs().squeeze(-1) < 0.999  # where atanh(a) recovers z accurately
    assert inside.float().mean() > 0.5
    assert torch.allclose(log_prob[inside], unit.log_prob(a).sum(-1, keepdim=True)[inside], atol=1e-4)
    assert torch.allclose(
        log_prob[inside], scaled.log_prob(u).sum(-1, keepdim=True)[inside] + math.log(2.0), atol=1e-4
    )
    assert bool((u.abs() <= 2.0).all()) and u.std() > 0.1
    with torch.no_grad():
        assert torch.allclose(actor.mean_action(x), 2.0 * torch.tanh(mu))
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            assert torch.equal(actor(x), actor.mean_action(x))
        with set_exploration_type(ExplorationType.RANDOM):
            assert not torch.equal(actor(x), actor.mean_action(x))
    saturated = torch.tensor([[30.0], [-30.0]])
    from rltorch.algorithms.sac import log_one_minus_tanh_squared

    assert torch.isfinite(log_one_minus_tanh_squared(saturated)).all()
    assert torch.allclose(log_one_minus_tanh_squared(saturated), 2 * (math.log(2) - 30.0) * torch.ones(2, 1))


@pytest.mark.parametrize("target_entropy, direction", [(5.0, 1), (-20.0, -1)])
def test_alpha_moves_toward_the_target_entropy(target_entropy, direction):
    """Entropy below the target raises alpha, above it lowers alpha; fixed_alpha keeps init_alpha."""
    cfg, info = sac_parts([f"algo.target_entropy={target_entropy}", "algo.alpha_lr=1e-2"])
    algorithm = build_algorithm(cfg, info)
    data = random_transitions(256)
    alphas = [float(algorithm.loss.alpha)]
    for _ in range(5):
        stats = algorithm.update(data)
        alphas.append(float(algorithm.loss.alpha))
    entropy = float(stats["entropy"])
    assert (entropy - target_entropy) * direction < 0
    steps = [b - a for a, b in zip(alphas, alphas[1:], strict=False)]
    assert all(step * direction > 0 for step in steps), alphas
    assert algorithm.scalars()["charts/alpha"] == pytest.approx(alphas[-1])
    for key in ("loss_actor", "loss_critic", "loss_alpha", "alpha", "entropy", "q_mean", "grad_norm_actor"):
        assert key in stats and torch.isfinite(stats[key]), key
    fixed_cfg, _ = sac_parts(["algo.fixed_alpha=true", "algo.init_alpha=0.2"])
    fixed = build_algorithm(fixed_cfg, info)
    fixed.update(data)
    assert float(fixed.loss.alpha) == pytest.approx(0.2)
    assert (
        len(fixed.optimizers()["actor"].param_groups) == 1 < len(algorithm.optimizers()["actor"].param_groups)
    )


@pytest.mark.parametrize(
    "override, message",
    [
        ("algo.alpha_lr=-1", "algo.alpha_lr must be > 0"),
        ("algo.init_alpha=0", "algo.init_alpha must be > 0"),
        ("algo.tau=0", r"algo.tau must be in \(0, 1\]"),
        ("algo.num_critics=0", "algo.num_critics must be >= 1"),
        ("algo.log_std_min=3", r"algo.log_std_min \(3.0\) must be < algo.log_std_max"),
    ],
)
def test_a_bad_sac_value_is_one_config_error_naming_it(tmp_path, override, message):
    cfg = compose_config([*QUIET, override])
    with pytest.raises(ConfigError, match=message) as error:
        train(cfg, tmp_path / "run")
    assert "\n" not in str(error.value)


def _parameters(path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["algorithm"]["modules"]


@pytest.mark.slow
def test_a_resumed_run_continues_exactly_and_the_checkpoint_state_round_trips(tmp_path):
    """256 steps, resumed to 384, equal an uninterrupted 384-step run of the same seed (networks,
    targets, log alpha, optimizers and buffer come back); checkpoint_state loads into a fresh
    algorithm that then updates identically."""
    common = [*QUIET, "eval.every=128", "eval.episodes=2", "checkpoint.every=128", "algo.learning_starts=64"]
    common += ["algo.batch_size=64"]
    first = train(compose_config([*common, "train.total_steps=256"]), tmp_path / "run")
    assert first["updates"] > 0 and not first["diverged"]
    (tmp_path / "run" / "summary.json").unlink()  # as if killed after its checkpoint at 256
    resumed = train(compose_config([*common, "train.total_steps=384"]), tmp_path / "run", resume=True)
    reference = train(compose_config([*common, "train.total_steps=384"]), tmp_path / "reference")
    assert resumed["segments"] == 2 and resumed["updates"] == reference["updates"]
    strip = [{k: v for k, v in h.items() if "wall_time" not in k} for h in resumed["eval_history"]]
    assert strip == [{k: v for k, v in h.items() if "wall_time" not in k} for h in reference["eval_history"]]
    mine, theirs = _parameters(resumed["final_checkpoint"]), _parameters(reference["final_checkpoint"])
    assert mine.keys() == theirs.keys() and "loss.log_alpha" in mine
    assert any(key.startswith("loss.target_critics.1.") for key in mine)
    for key in mine:
        assert torch.equal(mine[key], theirs[key]), key

    cfg = compose_config([*QUIET, "env=pendulum"])
    info = env_info(cfg.env, build_env(cfg.env, num_envs=1, seed=0, discrete=False))
    trained, fresh = build_algorithm(cfg, info), build_algorithm(cfg, info)
    trained.replay_buffer.extend(random_transitions(256))
    for _ in range(3):
        trained.update(trained.replay_buffer.sample())
    saved = io.BytesIO()
    torch.save(trained.checkpoint_state(), saved)
    saved.seek(0)
    fresh.load_checkpoint_state(torch.load(saved, weights_only=False))
    assert set(fresh.optimizers()) == {"actor", "critic"} and len(fresh.replay_buffer) == 256
    data = random_transitions(256)
    for algorithm in (trained, fresh):
        torch.manual_seed(11)
        algorithm.update(data)
    for (key, a), b in zip(trained.state_dict().items(), fresh.state_dict().values(), strict=True):
        assert torch.equal(a, b), key


@pytest.mark.slow
def test_a_short_run_on_the_gym_pendulum_beats_a_random_policy_by_far(tmp_path):
    """experiment=pendulum_sac for 2,500 env steps: a random policy scores about -1,200 on
    Pendulum-v1, the mean action after 1,000 steps still below -900; by 2,500 steps it gets past
    -400 (seed 0, evaluated every 500 steps: -1,238 at 1,000, -579 at 2,000, -146 at 2,500, -142 at
    3,000; the preset reaches -200 at 2,000-3,000 steps)."""
    cfg = compose_config(
        [
            "experiment=pendulum_sac",
            "logger=quiet",
            "seed=0",
            "train.total_steps=2500",
            "eval.every=1000",
            "eval.episodes=10",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    returns = [h["return_mean"] for h in summary["eval_history"]]
    assert returns[0] < -900, returns
    assert max(returns) > -400, returns
    assert not summary["diverged"]
