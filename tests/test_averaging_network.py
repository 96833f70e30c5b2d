"""Averaging RL for feed-forward networks: the head stays inside the range of its targets."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import HardUpdate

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
}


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
    seed=st.integers(0, 10_000),
)
def test_averaging_head_never_leaves_its_bound(
    states, actions, gamma, alpha, scale, trunk, variant, target_network, seed
):
    """max|theta_k| <= max(max|theta_0|, r_max / (1 - gamma)) for every step k (plain SGD, alpha <= 1)."""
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
