"""Averaging RL for feed-forward networks: the head stays inside the range of its targets."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import HardUpdate
from transitions import transition_batch

from rltorch.approximators import LinearQ, MLPFeatures, PrototypeFeatures
from rltorch.errors import ConfigError
from rltorch.mdp import FiniteMDP
from rltorch.objectives import ApproxQLoss


def random_mdp(states, actions, generator):
    P = torch.rand(states, actions, states, generator=generator) ** 3
    P = P / P.sum(-1, keepdim=True)
    R = torch.randn(states, actions, states, generator=generator) * 3
    terminal = torch.zeros(states, dtype=torch.bool)
    return FiniteMDP.from_dense(P, R, terminal)


AVERAGING_TRUNKS = {
    "softmax": lambda d: MLPFeatures(d, (16, 8), activation="tanh", output="softmax"),
    "normalized_relu": lambda d: MLPFeatures(d, (16, 8), activation="tanh", output="normalized_relu"),
    "prototype_rbf": lambda d: PrototypeFeatures(d, 8, hidden=(16,), embedding_dim=2, width=0.5),
    "prototype_rbf_top_k": lambda d: PrototypeFeatures(d, 8, hidden=(16,), embedding_dim=2, top_k=3),
    "prototype_rbf_sharp": lambda d: PrototypeFeatures(d, 8, hidden=(), width=0.3, temperature=0.05),
    "prototype_rbf_annealed": lambda d: PrototypeFeatures(
        d, 8, hidden=(16,), width=0.5, temperature=1.0, temperature_end=0.05, temperature_updates=30
    ),
    "prototype_rbf_balanced": lambda d: PrototypeFeatures(d, 8, hidden=(16,), top_k=3, load_balance=1.0),
    "prototype_rbf_frozen_late": lambda d: PrototypeFeatures(d, 8, hidden=(16,), width=0.5, trunk_updates=20),
    "prototype_rbf_bounded": lambda d: PrototypeFeatures(d, 8, hidden=(16,), top_k=3, bounded=True),
}


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(
    states=st.integers(2, 6),
    actions=st.integers(2, 4),
    gamma=st.floats(0.0, 0.99),
    alpha=st.floats(0.01, 1.0),
    scale=st.floats(0.0, 50.0),
    trunk=st.sampled_from(["frozen", "averaging", "standard"]),
    variant=st.sampled_from(sorted(AVERAGING_TRUNKS)),
    target_network=st.booleans(),
    reduction=st.sampled_from(["mean", "per_parameter", "per_parameter_counted"]),
    seed=st.integers(0, 10_000),
)
def test_averaging_head_never_leaves_its_bound(
    states, actions, gamma, alpha, scale, trunk, variant, target_network, reduction, seed
):
    """max|theta_k| <= max(max|theta_0|, r_max / (1 - gamma)) for every step k (plain SGD, alpha <= 1;
    per_parameter steps, with and without the visit-count step size)."""
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    mdp = random_mdp(states, actions, generator)
    trunk_net = AVERAGING_TRUNKS[variant](states)
    q = LinearQ(trunk_net, actions, init="uniform", init_low=-scale, init_high=scale)
    loss = ApproxQLoss(
        TensorDictModule(q, ["observation"], ["action_value"]),
        gamma=gamma,
        update="averaging",
        trunk=trunk,
        delay_value=target_network,
        reduction=reduction.removesuffix("_counted"),
        head_count=5.0 if reduction.endswith("_counted") else 0.0,
    )
    head = [p for name, p in loss.named_parameters() if name.endswith("theta")]
    trunk_params = [p for name, p in loss.named_parameters() if not name.endswith("theta")]
    optimizer = torch.optim.SGD([{"params": head, "lr": alpha}, {"params": trunk_params, "lr": 0.05}])
    updater = HardUpdate(loss, value_network_update_interval=5) if target_network else None
    r_max = float(mdp.reward.abs().max())
    bound = max(float(head[0].detach().abs().max()), r_max / (1 - gamma)) + 1e-4
    eye = torch.eye(states)
    for _ in range(60):
        state = torch.randint(states, (16,), generator=generator)
        action = torch.randint(actions, (16,), generator=generator)
        next_state, reward, terminated = mdp.sample(state, action, generator)
        batch = TensorDict(
            {
                "observation": eye[state],
                "action": action,
                "next": {
                    "observation": eye[next_state],
                    "reward": reward.unsqueeze(-1),
                    "terminated": terminated.unsqueeze(-1),
                    "done": terminated.unsqueeze(-1),
                },
            },
            batch_size=[16],
        )
        optimizer.zero_grad()
        loss(batch)["loss_q"].backward()
        optimizer.step()
        if updater is not None:
            updater.step()
        assert float(head[0].detach().abs().max()) <= bound


def _final_theta(run_dir):
    from rltorch.training.checkpoint import latest_checkpoint, load_checkpoint

    state = load_checkpoint(latest_checkpoint(run_dir / "checkpoints"))
    modules = state["algorithm"]["modules"]
    (theta,) = [
        v for k, v in modules.items() if k.startswith("loss.") and k.endswith("theta") and "target" not in k
    ]
    return theta


@pytest.mark.slow
def test_large_initial_parameters_diverge_the_standard_network_not_the_averaging_one(tmp_path):
    """Same env, init theta_0 ~ U[-1000, 1000] and plain SGD with alpha = 1: only the standard run blows up."""
    from rltorch.training import compose_config, train

    common = [
        "experiment=smoke",
        "logger=quiet",
        "algo.optimizer=sgd",
        "algo.lr=1.0",
        "algo.grad_clip=null",
        "algo.reward_scale=1.0",
        "approximator.init=uniform",
        "approximator.init_low=-1000",
        "approximator.init_high=1000",
        "train.total_steps=1024",
    ]
    standard = train(compose_config([*common, "approximator=mlp"]), tmp_path / "standard")
    averaging = train(
        compose_config([*common, "approximator=averaging_mlp", "algo.update=averaging", "algo.trunk=frozen"]),
        tmp_path / "averaging",
    )
    assert standard["diverged"] is True
    assert averaging["diverged"] is False
    r_max = 16.2736044  # Pendulum-v1: pi^2 + 0.1 * 8^2 + 0.001 * 2^2
    bound = max(1000.0, r_max / (1 - 0.98))
    assert float(_final_theta(tmp_path / "averaging").abs().max()) <= bound


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"num_prototypes": 1}, "num_prototypes"),
        ({"temperature": 0.0}, "temperature"),
        ({"temperature": -1.0}, "temperature"),
        ({"width": 0.0}, "width"),
        ({"top_k": 9}, "top_k"),
        ({"embedding_dim": 0}, "embedding_dim"),
        ({"temperature_end": 0.0}, "temperature_end"),
        ({"temperature_updates": 0}, "temperature_updates"),
        ({"trunk_updates": -1}, "trunk_updates"),
        ({"load_balance": -0.1}, "load_balance"),
    ],
)
def test_prototype_features_refuse_bad_input_naming_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        PrototypeFeatures(3, **({"num_prototypes": 8} | kwargs))


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("approximator.num_prototypes=1", "approximator.num_prototypes"),
        ("approximator.temperature=0", "approximator.temperature"),
        ("approximator.top_k=-1", "approximator.top_k"),
        ("approximator.load_balance=-0.5", "approximator.load_balance"),
        ("approximator.temperature_end=0", "approximator.temperature_end"),
        ("approximator.trunk_updates=-1", "approximator.trunk_updates"),
    ],
)
def test_prototype_rbf_config_refuses_bad_input_naming_the_key(tmp_path, override, key):
    from rltorch.training import compose_config, train

    cfg = compose_config(["experiment=smoke", "logger=quiet", "approximator=prototype_rbf", override])
    with pytest.raises(ConfigError, match=key):
        train(cfg, tmp_path / "run")


def test_prototype_weights_are_normalized_and_sparse_with_top_k():
    features = PrototypeFeatures(3, 16, hidden=(8,), top_k=4)
    weights = features(torch.randn(32, 3))
    assert torch.allclose(weights.sum(-1), torch.ones(32))
    assert bool((weights >= 0).all()) and bool(((weights > 0).sum(-1) <= 4).all())


def _prototype_loss(features, **kwargs):
    q = LinearQ(features, 2)
    return ApproxQLoss(
        TensorDictModule(q, ["observation"], ["action_value"]),
        gamma=0.0,
        update="averaging",
        reduction="per_parameter",
        **kwargs,
    )


def test_temperature_anneals_geometrically_per_update_and_survives_a_reload():
    features = PrototypeFeatures(
        2, 4, hidden=(), temperature=1.0, temperature_end=0.01, temperature_updates=4
    )
    loss = _prototype_loss(features)
    batch = transition_batch(
        torch.rand(8, 2), torch.zeros(8, dtype=torch.long), torch.ones(8), torch.rand(8, 2)
    )
    seen = []
    for _ in range(6):
        loss(batch)
        seen.append(features.temperature)
    assert seen == pytest.approx([1.0, 0.1**0.5, 0.1, 0.1**1.5, 0.01, 0.01])
    fresh_features = PrototypeFeatures(
        2, 4, hidden=(), temperature=1.0, temperature_end=0.01, temperature_updates=4
    )
    fresh = _prototype_loss(fresh_features)
    fresh.load_state_dict(loss.state_dict())
    assert int(fresh.num_updates) == 6 and fresh_features.temperature == pytest.approx(0.01)


def test_trunk_trains_for_trunk_updates_then_stays_fixed_while_the_head_learns():
    torch.manual_seed(0)
    features = PrototypeFeatures(2, 4, hidden=(8,), width=0.5, trunk_updates=2)
    loss = _prototype_loss(features, trunk="standard")
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.5)
    trunk = [p for name, p in loss.named_parameters() if not name.endswith("theta") and "target" not in name]
    head = [p for name, p in loss.named_parameters() if name.endswith("theta") and "target" not in name]
    with torch.no_grad():
        head[0].uniform_(-1.0, 1.0)
    batch = transition_batch(
        torch.rand(16, 2), torch.randint(2, (16,)), torch.rand(16) * 3, torch.rand(16, 2)
    )
    trunk_moved, head_moved = [], []
    for _ in range(4):
        trunk_before, head_before = [p.detach().clone() for p in trunk], head[0].detach().clone()
        optimizer.zero_grad()
        loss(batch)["loss_q"].backward()
        optimizer.step()
        trunk_moved.append(any(not torch.equal(a, p.detach()) for a, p in zip(trunk_before, trunk)))
        head_moved.append(not torch.equal(head_before, head[0].detach()))
    assert trunk_moved == [True, True, False, False]
    assert head_moved == [True, True, True, True]


def test_visit_count_step_size_moves_each_entry_c_over_c_plus_n_of_the_way():
    """theta_{i,a} <- theta + alpha c / (c + n_{i,a}) (ybar - theta), n the weight received before."""
    features = PrototypeFeatures(2, 3, hidden=(), width=0.5)
    loss = _prototype_loss(features, trunk="frozen", head_count=2.0)
    (theta,) = [p for name, p in loss.named_parameters() if name.endswith("theta") and "target" not in name]
    optimizer = torch.optim.SGD([theta], lr=0.5)
    observation = torch.tensor([[0.2, -0.4]]).expand(4, 2)
    batch = transition_batch(observation, torch.ones(4, dtype=torch.long), torch.full((4,), 3.0), observation)
    weights = features(observation[:1])[0].detach()
    expected = torch.zeros(3)
    for step in range(3):
        optimizer.zero_grad()
        loss(batch)["loss_q"].backward()
        optimizer.step()
        expected = expected + 0.5 * 2.0 / (2.0 + 4 * step * weights) * (3.0 - expected)
        assert torch.allclose(theta.detach()[:, 1], expected, atol=1e-5)
        assert torch.equal(theta.detach()[:, 0], torch.zeros(3))


def test_load_balance_is_zero_at_uniform_use_and_evens_out_the_use_of_two_prototypes():
    features = PrototypeFeatures(2, 2, hidden=(), width=0.3, load_balance=2.0)
    assert float(features.balance_loss(torch.eye(2))) == pytest.approx(0.0, abs=1e-6)
    assert float(features.balance_loss(torch.eye(2)[[0, 0, 0]])) == pytest.approx(2.0 * (2 - 1))
    with torch.no_grad():
        features.centers.copy_(torch.tensor([[-0.1, 0.0], [0.4, 0.0]]))
    loss = _prototype_loss(features, trunk="standard")
    observation = torch.rand(32, 2, generator=torch.Generator().manual_seed(0)) * 0.2 - 0.1
    batch = transition_batch(observation, torch.zeros(32, dtype=torch.long), torch.zeros(32), observation)
    optimizer = torch.optim.SGD([features.centers], lr=0.02)
    with torch.no_grad():
        before = float(features.balance_loss(features(observation)))
    for _ in range(100):
        optimizer.zero_grad()
        loss(batch)["loss_q"].backward()
        optimizer.step()
    with torch.no_grad():
        after = float(features.balance_loss(features(observation)))
    assert before > 0.2 and after < 0.25 * before


def test_top_k_weights_and_gradients_match_the_dense_softmax_restricted_to_the_k_nearest():
    """The recomputed-logit top-k path equals softmax over the k largest of the full logits, grads too."""
    torch.manual_seed(0)
    features = PrototypeFeatures(3, 32, hidden=(8,), width=0.3, top_k=5, temperature=0.7)
    x = torch.randn(16, 3)
    weights = features(x)
    upstream = torch.randn_like(weights)
    fast = torch.autograd.grad((weights * upstream).sum(), [features.centers, features.log_width])
    e = features.embedding(x)
    distance = (e.unsqueeze(-2) - features.centers).pow(2).sum(-1)
    logits = -0.5 * distance * torch.exp(-2 * features.log_width) / 0.7
    kept = logits.topk(5, -1)
    reference = torch.zeros_like(logits).scatter(-1, kept.indices, torch.softmax(kept.values, -1))
    slow = torch.autograd.grad((reference * upstream).sum(), [features.centers, features.log_width])
    assert torch.allclose(weights, reference, atol=1e-6)
    for a, b in zip(fast, slow, strict=True):
        assert torch.allclose(a, b, atol=1e-5)
    assert float(fast[0].abs().sum()) > 0
