"""The natural actor-critic (issue 20 section 1) against exact answers on the scalar LQR.

The closed forms of :mod:`rltorch.envs.lqr` (value, policy gradient, Fisher matrix, natural gradient,
Riccati gain of the linear Gaussian policy u = -k x + sigma eps) are first checked by a Monte-Carlo of
the env itself (common random numbers, finite differences); then the compatible features against the
score of the Gaussian, the learned w against F^-1 grad J, the learner against the Riccati gain, the
plain (non-compatible) critic beside it, and ``algo=nac`` through the training app.

The exact tests use a linear actor h = vartheta x (so k = -vartheta) and the critic V = theta_1 x^2 +
theta_0, which holds V_k exactly (:class:`Powers`).
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from rltorch.algorithms.nac import (
    CompatibleFeatures,
    EpisodicNaturalActorCriticUpdate,
    LSTDNaturalActorCriticUpdate,
    NaturalActorCriticUpdate,
)
from rltorch.algorithms.networks import StateActionValue
from rltorch.approximators import LinearPolicy, LinearV
from rltorch.approximators.features import FeatureMap, FuzzyGrid, IdentityFeatures, MLPFeatures
from rltorch.envs.lqr import ScalarLQR, ScalarLQREnv
from rltorch.errors import ConfigError
from rltorch.objectives import ActorCriticLoss
from rltorch.training import compose_config, train

QUIET = ["logger=quiet", "experiment=smoke"]
LQR = ["env=lqr", "actor=fuzzy", "actor.num_points=[3]", "approximator=fuzzy", "approximator.num_points=[9]"]
PLANT = ScalarLQR(1.0, 1.0, 1.0, 1.0)  # the env's defaults
GAMMA = 0.9
SIGMA = 0.5


class Powers(FeatureMap):
    """phi(x) = [x^p for p in powers] of a scalar x."""

    in_dim = 1

    def __init__(self, powers):
        super().__init__()
        self.powers = list(powers)
        self.num_features = len(self.powers)

    def forward(self, x):
        x = self._check_input(x)
        return torch.cat([x**p for p in self.powers], -1)


def linear_nac(k0: float, *, plain: bool = False, actor_lr: float = 0.02) -> NaturalActorCriticUpdate:
    """h = vartheta x with vartheta = -k0, V on [x^2, 1]; plain: A_w on a 5 x 5 fuzzy grid over (x, u)."""
    actor = TensorDictModule(LinearPolicy(IdentityFeatures(1), [-10.0], [10.0]), ["observation"], ["action"])
    with torch.no_grad():
        actor.module.theta.fill_(-k0)
    critic = TensorDictModule(LinearV(Powers([2, 0])), ["observation"], ["state_value"])
    loss = ActorCriticLoss(actor, critic, gamma=GAMMA)
    advantage = StateActionValue(LinearV(FuzzyGrid([-4.0, -10.0], [4.0, 10.0], [5, 5]))) if plain else None
    return NaturalActorCriticUpdate(
        loss,
        torch.optim.SGD(critic.parameters(), lr=0.5),
        actor_lr=actor_lr,
        advantage_lr=0.05,
        advantage=advantage,
    )


def gain(rule: NaturalActorCriticUpdate) -> float:
    return -float(rule.loss.actor_network.module.theta.detach())


def run_online(rule: NaturalActorCriticUpdate, steps: int, copies: int = 256, seed: int = 0) -> list[float]:
    """The learner on ``copies`` LQR envs stepped together (100-step episodes), one update per step;
    the gain after every update."""
    torch.manual_seed(seed)
    env = ScalarLQREnv(copies, max_steps=100, seed=seed)
    policy = rule.loss.actor_network.module
    sigma = torch.tensor([SIGMA])
    td, gains = env.reset(), []
    for _ in range(steps):
        with torch.no_grad():
            td["action"] = policy.unclipped(td["observation"]) + SIGMA * torch.randn(copies, 1)
        td, next_td = env.step_and_maybe_reset(td)
        rule(td, sigma)
        td = next_td
        gains.append(gain(rule))
    return gains


def discounted_rollouts(k: float, *, sigma: float, noise: float, copies: int, steps: int, seed: int):
    """Per copy: sum_t gamma^t r_t and sum_t gamma^t psi_t^2 (psi = -eps x / sigma) under u = -k x + sigma eps,
    float64, the same random numbers for every k."""
    env = ScalarLQREnv(copies, noise_std=noise, max_steps=steps + 1, dtype=torch.float64, seed=seed)
    generator = torch.Generator().manual_seed(seed + 1)
    td = env.reset()
    returns = torch.zeros(copies, dtype=torch.float64)
    fisher = torch.zeros(copies, dtype=torch.float64)
    for t in range(steps):
        eps = torch.randn(copies, 1, generator=generator, dtype=torch.float64)
        x = td["observation"]
        td["action"] = -k * x + sigma * eps
        td = env.step(td).get("next")
        returns += GAMMA**t * td["reward"].squeeze(-1)
        fisher += GAMMA**t * (eps * x / sigma).squeeze(-1).square()
    return returns, fisher


def test_closed_forms_match_a_monte_carlo_of_the_env():
    """J(k), dJ/dk and F(k) of the docstring of rltorch.envs.lqr against 20,000 rollouts of the env (with
    process noise, starts U[-1, 1), E x_0^2 = 1/3): J and F by their sample means, dJ/dk by central
    differences with common random numbers, each within 4 standard errors (+ the O(h^2) of the difference)."""
    plant = ScalarLQR(1.0, 1.0, 1.0, 1.0, noise_std=0.1)
    k, h, sigma, m0 = 0.3, 0.01, 0.3, 1.0 / 3.0
    run = dict(sigma=sigma, noise=0.1, copies=20_000, steps=200, seed=7)
    (low, _), (mid, fisher), (high, _) = (discounted_rollouts(g, **run) for g in (k - h, k, k + h))

    def close(samples, exact, slack=0.0):
        error = float(samples.std() / samples.numel() ** 0.5)
        assert abs(float(samples.mean()) - exact) < 4 * error + slack, (float(samples.mean()), exact, error)

    close(mid, plant.objective(k, sigma, GAMMA, m0))
    close(fisher, plant.fisher(k, sigma, GAMMA, m0))
    exact_gradient = plant.gradient(k, sigma, GAMMA, m0)
    close((high - low) / (2 * h), exact_gradient, slack=1e-3 * abs(exact_gradient))
    monte_carlo_natural = float((high - low).mean() / (2 * h) / fisher.mean())
    assert monte_carlo_natural == pytest.approx(plant.natural_gradient(k, sigma, GAMMA), rel=0.02)
    assert plant.natural_gradient(k, sigma, GAMMA) == pytest.approx(2 * sigma**2 * plant.g(k, GAMMA))


def test_the_riccati_gain_solves_the_riccati_equation_and_maximises_j():
    p, k = PLANT.riccati(GAMMA)
    a, b, q, r = PLANT.a, PLANT.b, PLANT.q, PLANT.r
    assert p == pytest.approx(q + GAMMA * a * a * p - (GAMMA * a * b * p) ** 2 / (r + GAMMA * b * b * p))
    assert PLANT.value(k, 0.0, GAMMA)[0] == pytest.approx(p)
    assert PLANT.g(k, GAMMA) == pytest.approx(0.0, abs=1e-12)
    for other in (k - 0.05, k + 0.05):
        assert PLANT.objective(other, SIGMA, GAMMA, 1.0) < PLANT.objective(k, SIGMA, GAMMA, 1.0)
    env = ScalarLQREnv(1)
    assert env.model == PLANT and env.capabilities().dynamics is not None
    assert ScalarLQREnv(1, noise_std=0.1).capabilities().dynamics is None  # the step is no longer the map


def gaussian_score(policy: LinearPolicy, x, u, sigma) -> torch.Tensor:
    """grad_vartheta log N(u; h(x), sigma^2) for each sample, by autograd one sample at a time."""
    rows = []
    for xb, ub in zip(x, u, strict=True):
        log_prob = torch.distributions.Normal(policy.unclipped(xb.unsqueeze(0)), sigma).log_prob(ub).sum()
        grads = torch.autograd.grad(log_prob, [p for p in policy.parameters() if p.requires_grad])
        rows.append(torch.cat([g.reshape(-1) for g in grads]))
    return torch.stack(rows)


@pytest.mark.parametrize(
    "make_policy",
    [
        lambda: LinearPolicy(
            FuzzyGrid([-2.0, -2.0], [2.0, 2.0], [3, 4]), [-1.0, -3.0], [1.0, 3.0], init="normal"
        ),
        lambda: LinearPolicy(
            FuzzyGrid([-2.0, -2.0], [2.0, 2.0], [3, 3]), [-1.0, -3.0], [1.0, 3.0], odd=True, init="normal"
        ),
        lambda: LinearPolicy(
            MLPFeatures(2, hidden=[8, 8], activation="tanh"),
            [-1.0, -3.0],
            [1.0, 3.0],
            squash="tanh",
            init="normal",
        ),
    ],
    ids=["fuzzy_closed_form", "fuzzy_odd", "mlp_tanh"],
)
def test_compatible_features_are_the_score_and_the_gradient_of_the_advantage(make_policy):
    """psi = grad_vartheta log pi(u|x) (a 2-D action, sigma per dimension); the compatibility condition
    grad_w A_w(x, u) = psi; the closed form of a linear actor equals the per-sample gradients."""
    torch.manual_seed(0)
    policy = make_policy()
    x = torch.rand(16, 2) * 4 - 2
    sigma = torch.tensor([0.2, 0.7])
    u = policy.unclipped(x).detach() + sigma * torch.randn(16, 2)
    features = CompatibleFeatures(policy)
    psi = features(x, u, sigma)
    torch.testing.assert_close(psi, gaussian_score(policy, x, u, sigma), rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        factor = (u - policy.unclipped(x)) / sigma.square()
    torch.testing.assert_close(features.per_sample(x, factor), psi, rtol=1e-5, atol=1e-6)
    assert features.closed_form == (not policy.odd and policy.squash == "clip")
    actor = TensorDictModule(policy, ["observation"], ["action"])
    critic = TensorDictModule(
        LinearV(FuzzyGrid([-2.0, -2.0], [2.0, 2.0], [3, 3])), ["observation"], ["state_value"]
    )
    rule = NaturalActorCriticUpdate(
        ActorCriticLoss(actor, critic, gamma=0.9),
        torch.optim.SGD(critic.parameters(), lr=0.1),
        actor_lr=0.1,
        advantage_lr=0.1,
    )
    with torch.no_grad():
        rule.w.normal_()
    for b in (0, 7):
        (grad_w,) = torch.autograd.grad(
            rule.advantage_of(x[b : b + 1], u[b : b + 1], psi[b : b + 1]).sum(), rule.w
        )
        torch.testing.assert_close(grad_w, psi[b])


def iid_updates(rule: NaturalActorCriticUpdate, k: float, steps: int, keep: int) -> dict[str, list[float]]:
    """``steps`` updates on 512 independent transitions each, x ~ U[-1.5, 1.5] (E x^2 = 0.75), u = -k x +
    sigma eps, x' and r from the env's exact ``dynamics``; of the last ``keep``: the actor's step, w and
    the vanilla estimate mean Delta psi."""
    env = ScalarLQREnv(1)
    generator = torch.Generator().manual_seed(0)
    sigma = torch.tensor([SIGMA])
    kept = {"step": [], "w": [], "vanilla": []}
    direction = rule.direction

    def record(*args):
        step = direction(*args)
        kept["step"].append(float(step[0]))
        return step

    rule.direction = record
    for _ in range(steps):
        x = torch.rand(512, 1, generator=generator) * 3 - 1.5
        u = -k * x + SIGMA * torch.randn(512, 1, generator=generator)
        next_x, reward = env.dynamics(x, u)
        data = TensorDict(
            {
                "observation": x,
                "action": u,
                ("next", "observation"): next_x,
                ("next", "reward"): reward,
                ("next", "terminated"): torch.zeros(512, 1, dtype=torch.bool),
                ("next", "done"): torch.zeros(512, 1, dtype=torch.bool),
            },
            batch_size=[512],
        )
        rule(data, sigma)
        if rule.compatible:
            kept["w"].append(float(rule.w.detach()))
        psi = rule.psi(x, u, sigma).squeeze(-1)
        kept["vanilla"].append(float((psi * data["advantage"].squeeze(-1)).mean()))
    return {key: values[-keep:] for key, values in kept.items()}


def block_mean_and_error(values: list[float], block: int = 50) -> tuple[float, float]:
    """The mean of a correlated series and its standard error from the means of blocks of ``block``."""
    blocks = torch.tensor(values[: len(values) // block * block]).reshape(-1, block).mean(-1)
    return float(blocks.mean()), float(blocks.std() / len(blocks) ** 0.5)


@pytest.mark.slow
def test_learned_w_is_the_exact_natural_gradient_and_the_plain_gradient_is_not():
    """Policy frozen at k = 0.3 (actor_lr = 0), transitions x ~ U[-1.5, 1.5] (not the on-policy states:
    the natural gradient does not depend on them), 1,000 updates: the mean w of the last 500 is
    F^-1 dJ/dvartheta = -2 sigma^2 G_k within 3 %; the vanilla estimate mean Delta psi is F_d w with
    F_d = E[x^2] / sigma^2 = 3 (within 5 %), three times the natural one."""
    k = 0.3
    rule = linear_nac(k, actor_lr=0.0)
    kept = iid_updates(rule, k, 1000, 500)
    assert gain(rule) == pytest.approx(k)
    natural = -PLANT.natural_gradient(k, SIGMA, GAMMA)
    w, _ = block_mean_and_error(kept["w"])
    assert w == pytest.approx(natural, rel=0.03), (w, natural)
    plain_gradient, _ = block_mean_and_error(kept["vanilla"])
    fisher = 0.75 / SIGMA**2
    assert plain_gradient == pytest.approx(fisher * natural, rel=0.05), (plain_gradient, fisher * natural)
    assert abs(plain_gradient - w) > abs(w)


@pytest.mark.slow
def test_the_riccati_gain_is_a_fixed_point_with_the_compatible_critic_only():
    """Frozen at the Riccati gain (actor_lr = 0), the transitions of the test above, the actor steps of
    the last 500 of 1,000 updates: the compatible critic's w averages to the exact natural gradient 0
    within 3 standard errors; the plain critic's step (a 5 x 5 fuzzy grid over (x, u), the same natural
    step F^-1 mean psi A_w) is more than 10 standard errors from 0: the exact optimum is no fixed point
    of the learner with it."""
    _, exact = PLANT.riccati(GAMMA)
    steps = {}
    for plain in (False, True):
        kept = iid_updates(linear_nac(exact, plain=plain, actor_lr=0.0), exact, 1000, 500)
        steps[plain] = block_mean_and_error(kept["step"])
    (compatible, compatible_error), (plain, plain_error) = steps[False], steps[True]
    assert abs(compatible) < 3 * compatible_error, steps
    assert abs(plain) > 10 * plain_error, steps


@pytest.mark.parametrize("k0", [0.1, 1.0, 1.6])
def test_the_natural_actor_critic_converges_to_the_riccati_gain(k0):
    """Online on 256 copies, sigma = 0.5, alpha_actor = 0.02 < beta = 0.05 < alpha_critic = 0.5: from
    below, above and far above, the gain is within 0.01 of the Riccati gain K = 0.5884 after 600
    updates (150k env steps) and stays there."""
    _, exact = PLANT.riccati(GAMMA)
    gains = run_online(linear_nac(k0), 600)
    assert all(abs(g - exact) < 0.01 for g in gains[-100:]), (gains[-100:][::20], exact)


@pytest.mark.slow
@pytest.mark.parametrize(
    "features",
    [
        ["algo.critic_features=compatible"],
        ["algo.critic_features=plain"],
        ["algo.natural_gradient=episodic", "algo.episodes_per_update=8", "algo.episodic_baseline=critic"],
        ["algo.natural_gradient=lstd", "algo.lstd_lambda=0.5", "algo.lstd_forget=0.5"],
    ],
    ids=["compatible", "plain", "episodic", "lstd"],
)
def test_nac_trains_checkpoints_and_resumes_through_the_app(tmp_path, features):
    overrides = [*QUIET, "algo=nac", *LQR, "algo.actor_odd=true", *features]
    cfg = compose_config([*overrides, "train.total_steps=512", "eval.every=0", "checkpoint.every=256"])
    run_dir = tmp_path / "run"
    first = train(cfg, run_dir)
    assert first["env_steps"] == 512 and first["updates"] > 0 and not first["diverged"]
    assert first["algo"] == "nac"
    (run_dir / "summary.json").unlink()
    longer = compose_config([*overrides, "train.total_steps=768", "eval.every=0", "checkpoint.every=256"])
    resumed = train(longer, run_dir, resume=True)
    assert resumed["env_steps"] == 768 and resumed["segments"] == 2 and resumed["updates"] > first["updates"]


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["algo=nac", "env=cleaning_robot"], "algo='nac' needs a continuous"),
        (["algo=nac", "algo.actor_lr=0"], "algo.actor_lr must be > 0"),
        (["algo=nac", "algo.advantage_lr=-0.1"], "algo.advantage_lr must be > 0"),
        (["algo=nac", "algo.exploration.start=0"], r"algo.exploration.start must be in \(0, 1\]"),
        (
            ["algo=nac", "algo.critic_features=natural"],
            r"algo.critic_features='natural' is not one of \['compatible'",
        ),
        (
            ["algo=nac", "algo.critic_features=plain", "actor.hidden=[64,64]"],
            "critic_features='plain' keeps a",
        ),
        (["algo=nac", "algo.fisher_rate=0"], r"algo.fisher_rate must be in \(0, 1\]"),
        (
            ["algo=nac", "algo.natural_gradient=episodic", "algo.critic_features=plain"],
            "estimates w on the compatible features psi",
        ),
        (
            ["algo=nac", "algo.natural_gradient=episodic", "actor.hidden=[64,64]"],
            "natural_gradient='episodic' keeps a 4481 x 4481 regression",
        ),
        (
            ["algo=nac", "algo.natural_gradient=episodic", "collector.backend=async"],
            "collector.backend='async' collects one batch behind",
        ),
        (["algo=nac", "algo.episodes_per_update=0"], "algo.episodes_per_update must be"),
        (
            ["algo=nac", "algo.natural_gradient=lstd", "approximator=mlp"],
            "natural_gradient='lstd' solves V's weights on fixed features",
        ),
        (
            ["algo=nac", *LQR, "algo.natural_gradient=lstd", "algo.angle_tolerance=200"],
            r"must be in \(0, 180\]",
        ),
        (["algo=nac", "algo.lstd_forget=1.5"], r"algo.lstd_forget must be in \[0, 1\]"),
        (
            ["algo=nac", "algo.natural_gradient=lstdq"],
            r"algo.natural_gradient='lstdq' is not one of \['incremental', 'episodic', 'lstd'\]",
        ),
        (["algo=nac", "algo.episodic_baseline=zero"], r"algo.episodic_baseline='zero' is not one of"),
    ],
)
def test_bad_nac_input_is_one_clear_error(tmp_path, overrides, message):
    cfg = compose_config([*QUIET, *overrides])
    with pytest.raises(ConfigError, match=message):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def episodic_nac(
    k0: float, copies: int, *, baseline: str = "constant", actor_lr: float = 0.0, episodes: int = 10**9
) -> EpisodicNaturalActorCriticUpdate:
    """The episodic form (Peters & Schaal 2008) with h = vartheta x, vartheta = -k0, and V on [x^2, 1]
    (set to the exact V_k0 for the critic baseline, then learned by TD with SGD 0.5)."""
    actor = TensorDictModule(LinearPolicy(IdentityFeatures(1), [-10.0], [10.0]), ["observation"], ["action"])
    critic = TensorDictModule(LinearV(Powers([2, 0])), ["observation"], ["state_value"])
    p, c = PLANT.value(k0, SIGMA, GAMMA)
    with torch.no_grad():
        actor.module.theta.fill_(-k0)
        critic.module.theta.copy_(torch.tensor([-p, -c]).view_as(critic.module.theta))
    return EpisodicNaturalActorCriticUpdate(
        ActorCriticLoss(actor, critic, gamma=GAMMA),
        torch.optim.SGD(critic.parameters(), lr=0.5 if actor_lr else 0.0),
        actor_lr=actor_lr,
        num_envs=copies,
        episodes_per_update=episodes,
        baseline=baseline,
    )


def episode_batch(rule, env: ScalarLQREnv, td, steps: int):
    """``steps`` steps of every copy under u = h(x) + sigma eps, as a collector batch [copies, steps]."""
    policy = rule.loss.actor_network.module
    keys = ["observation", "action", ("next", "observation"), ("next", "reward")]
    keys += [("next", "done"), ("next", "terminated")]
    out = []
    for _ in range(steps):
        with torch.no_grad():
            td["action"] = policy.unclipped(td["observation"]) + SIGMA * torch.randn(td.shape[0], 1)
        td, next_td = env.step_and_maybe_reset(td)
        out.append(td.select(*keys))
        td = next_td
    return torch.stack(out, 1), td


@pytest.mark.slow
@pytest.mark.parametrize("baseline", ["constant", "critic"])
def test_the_episodic_w_is_the_exact_natural_gradient_and_its_plain_estimate_is_f_w(baseline):
    """Policy frozen at k = 0.3, 4 x 8,192 episodes of 100 steps from x_0 ~ U[-1, 1): the episodic
    regression's w is F^-1 dJ/dvartheta = -2 sigma^2 G_k within 4 %, with either baseline; the vanilla
    estimate of the same episodes, mean_i Phi_i (R_i - J) with psi = eps x / sigma computed here, is
    F_e w, F_e = sum_t gamma^2t E[x_t^2] / sigma^2 in closed form (the regression weights step t by
    gamma^2t; the natural gradient of the LQR is the same for every state weighting), within 5 %:
    about 9 times w. The env and the exploration noise are seeded apart (torch's CPU generator gives
    uniform starts and Gaussian noise from one stream when both are seeded alike)."""
    k, copies, steps = 0.3, 8192, 100
    natural = -PLANT.natural_gradient(k, SIGMA, GAMMA)
    fisher = PLANT.visits(k, SIGMA, GAMMA**2, 1 / 3) / SIGMA**2
    discount = GAMMA ** torch.arange(steps, dtype=torch.float64)
    ws, plain = [], []
    for seed in range(4):
        torch.manual_seed(seed)
        rule = episodic_nac(k, copies, baseline=baseline)
        env = ScalarLQREnv(copies, max_steps=steps, seed=1000 + seed)
        data, _ = episode_batch(rule, env, env.reset(), steps)
        rule(data, torch.tensor([SIGMA]))
        assert int(rule.episodic.episodes) == copies and gain(rule) == pytest.approx(k)
        w, episode_value = rule.episodic.solve()
        ws.append(float(w))
        x = data["observation"].squeeze(-1).double()
        psi = (data["action"].squeeze(-1).double() + k * x) * x / SIGMA**2
        returns = data["next", "reward"].squeeze(-1).double() @ discount
        plain.append(float(((psi @ discount) * (returns - returns.mean())).mean()))
        if baseline == "constant":
            assert float(episode_value) == pytest.approx(float(returns.mean()), rel=0.02)
    assert sum(ws) / 4 == pytest.approx(natural, rel=0.04), (ws, natural)
    assert sum(plain) / 4 == pytest.approx(fisher * natural, rel=0.05), (plain, fisher * natural)
    assert fisher > 8


@pytest.mark.parametrize("k0, baseline", [(0.1, "constant"), (1.0, "critic"), (1.6, "constant")])
def test_the_episodic_natural_actor_critic_converges_to_the_riccati_gain(k0, baseline):
    """2,048 copies, 50-step episodes, one actor step of 0.2 w per batch of 2,048 episodes: from
    below, above and far above, the mean gain of updates 31-40 is within 0.01 of the Riccati gain
    K = 0.5884 and each of them within 0.03 (the jitter is 0.2 times w's sampling error)."""
    _, exact = PLANT.riccati(GAMMA)
    torch.manual_seed(0)
    copies, steps = 2048, 50
    rule = episodic_nac(k0, copies, baseline=baseline, actor_lr=0.2, episodes=copies)
    env = ScalarLQREnv(copies, max_steps=steps, seed=1000)
    td, gains = env.reset(), []
    for _ in range(40):
        data, td = episode_batch(rule, env, td, steps)
        rule(data, torch.tensor([SIGMA]))
        gains.append(gain(rule))
    last = torch.tensor(gains[-10:])
    assert abs(float(last.mean()) - exact) < 0.01, (gains[::5], exact)
    assert float((last - exact).abs().max()) < 0.03, (gains[-10:], exact)


def lstd_nac(
    k0: float, copies: int, *, lmbda: float = 0.0, actor_lr: float = 0.0
) -> LSTDNaturalActorCriticUpdate:
    """The LSTD-Q(lambda) form (Peters & Schaal 2008) with h = vartheta x, vartheta = -k0, V on [x^2, 1]."""
    actor = TensorDictModule(LinearPolicy(IdentityFeatures(1), [-10.0], [10.0]), ["observation"], ["action"])
    critic = TensorDictModule(LinearV(Powers([2, 0])), ["observation"], ["state_value"])
    with torch.no_grad():
        actor.module.theta.fill_(-k0)
    return LSTDNaturalActorCriticUpdate(
        ActorCriticLoss(actor, critic, gamma=GAMMA),
        torch.optim.SGD(critic.parameters(), lr=0.0),
        actor_lr=actor_lr,
        num_envs=copies,
        lmbda=lmbda,
    )


@pytest.mark.parametrize("lmbda", [0.0, 0.9])
def test_lstd_q_gives_the_exact_value_and_natural_gradient(lmbda):
    """Policy frozen at k = 0.3, 4 x 1,024 copies x 100 steps: LSTD-Q(lambda)'s w is F^-1 dJ/dvartheta
    within 3 % and its v is the exact V_k = -(P_k x^2 + c_k) within 2 % (written into the critic), for
    lambda 0 and 0.9: A_k(x, u) is psi^T w plus a term in eps^2 - 1 that neither psi nor phi(x) can
    hold and that is uncorrelated with both, so the projection loses nothing of w."""
    k = 0.3
    p, c = PLANT.value(k, SIGMA, GAMMA)
    estimates = []
    for seed in range(4):
        torch.manual_seed(seed)
        rule = lstd_nac(k, 1024, lmbda=lmbda)
        env = ScalarLQREnv(1024, max_steps=100, seed=1000 + seed)
        data, _ = episode_batch(rule, env, env.reset(), 100)
        rule(data, torch.tensor([SIGMA]))
        assert gain(rule) == pytest.approx(k)
        v, w = rule.lstd.solve()
        torch.testing.assert_close(rule.loss.critic_network.module.theta.detach().reshape(-1), v.float())
        estimates.append([float(w), *v.tolist()])
    w, v_square, v_constant = torch.tensor(estimates).mean(0).tolist()
    assert w == pytest.approx(-PLANT.natural_gradient(k, SIGMA, GAMMA), rel=0.03), estimates
    assert v_square == pytest.approx(-p, rel=0.02) and v_constant == pytest.approx(-c, rel=0.02), estimates


@pytest.mark.parametrize("k0", [0.1, 1.0, 1.6])
def test_the_lstd_natural_actor_critic_converges_to_the_riccati_gain(k0):
    """256 copies, batches of 10 steps, an actor step of 0.3 w whenever w keeps its direction (sign)
    from one batch to the next, the statistics then started afresh: from below, above and far above,
    the mean gain of batches 81-100 (256k env steps) is within 0.01 of K = 0.5884 and each within 0.03."""
    _, exact = PLANT.riccati(GAMMA)
    torch.manual_seed(0)
    rule = lstd_nac(k0, 256, actor_lr=0.3)
    env = ScalarLQREnv(256, max_steps=100, seed=1000)
    td, gains = env.reset(), []
    for _ in range(100):
        data, td = episode_batch(rule, env, td, 10)
        rule(data, torch.tensor([SIGMA]))
        gains.append(gain(rule))
    last = torch.tensor(gains[-20:])
    assert int(rule.actor_steps) >= 30
    assert abs(float(last.mean()) - exact) < 0.01, (gains[::10], exact)
    assert float((last - exact).abs().max()) < 0.03, (gains[-20:], exact)


def test_episodes_that_begin_before_the_first_update_or_under_an_older_policy_are_not_counted():
    """4 copies with 10-step episodes: after ``begin(from_reset=False)`` (5 steps went unseen) the
    episodes in progress are dropped at their end and the next ones count; a solve (an actor step)
    2 steps into an episode drops those episodes again, and the ones begun after it count."""
    torch.manual_seed(0)
    rule = episodic_nac(0.3, 4)
    env = ScalarLQREnv(4, max_steps=10, seed=1000)
    _, td = episode_batch(rule, env, env.reset(), 5)
    rule.episodic.begin(from_reset=False)
    counts = []

    def learn(steps):
        nonlocal td
        data, td = episode_batch(rule, env, td, steps)
        rule(data, torch.tensor([SIGMA]))
        counts.append(int(rule.episodic.episodes))

    for steps in (5, 5, 5, 2):
        learn(steps)
    rule.episodic.solve()
    for _ in range(4):
        learn(5)
    assert counts == [0, 0, 4, 4, 0, 0, 0, 4], counts


def test_a_diverging_continuous_run_ends_diverged_not_on_its_own_nan_actions(tmp_path):
    """A critic step of 1000 makes the natural actor-critic's losses non-finite within a few updates:
    the run ends ``diverged`` with the summary (no evaluation of the NaN policy, whose actions the
    LQR env would refuse), no final checkpoint, and the cause in ``diverged_at``."""
    cfg = compose_config(
        [
            "algo=nac",
            "env=lqr",
            "logger=quiet",
            "train.total_steps=2000",
            "eval.episodes=2",
            "algo.critic_lr=1000",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    assert summary["diverged"] and summary["env_steps"] < 2000
    assert "non-finite" in summary["diverged_at"]["reason"]
    assert summary["eval"]["episodes"] == 0 and summary["final_checkpoint"] is None
