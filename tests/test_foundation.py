"""Unit checks of the foundation against independent computations."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs
from transitions import transition_batch

from rltorch.approximators import (
    ActionGrid,
    FuzzyGrid,
    IdentityFeatures,
    LinearQ,
    MLPFeatures,
    Normalized,
    OneHot,
    RBFGrid,
    TileCoding,
    action_grid,
)
from rltorch.envs import CleaningRobotEnv, DivergenceEnv, MazeEnv, make_env, maze_mdp
from rltorch.errors import ConfigError
from rltorch.exploration import EpsilonSchedule, greedy_action
from rltorch.mdp import FiniteMDP
from rltorch.objectives import ApproxQLoss
from rltorch.planning import q_iteration, sample_based_q_iteration


def random_mdp(states=5, actions=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    P = torch.rand(states, actions, states, generator=g)
    P = P / P.sum(-1, keepdim=True)
    R = torch.randn(states, actions, states, generator=g)
    terminal = torch.zeros(states, dtype=torch.bool)
    terminal[-1] = True
    return FiniteMDP.from_dense(P, R, terminal), P, R


def test_stochastic_value_iteration_solves_the_bellman_equation():
    mdp, P, R = random_mdp()
    result = q_iteration(mdp, 0.9)
    q = result.q
    v = q.max(-1).values.masked_fill(mdp.terminal, 0.0)
    bellman = torch.einsum("sat,sat->sa", P, R + 0.9 * v)
    bellman[mdp.terminal] = 0.0
    torch.testing.assert_close(q, bellman, atol=1e-5, rtol=0)
    # policy evaluation of the greedy policy by a linear solve gives the same values
    live = ~mdp.terminal
    policy = q.argmax(-1)
    P_pi = P[torch.arange(5), policy][live][:, live]
    r_pi = torch.einsum("st,st->s", P[torch.arange(5), policy], R[torch.arange(5), policy])[live]
    v_pi = torch.linalg.solve(torch.eye(int(live.sum())) - 0.9 * P_pi, r_pi)
    torch.testing.assert_close(v[live], v_pi, atol=1e-4, rtol=0)


def test_batched_discounts_match_separate_runs():
    mdp, _, _ = random_mdp(seed=1)
    batched = q_iteration(mdp, torch.tensor([0.0, 0.5, 0.95]))
    for i, gamma in enumerate([0.0, 0.5, 0.95]):
        torch.testing.assert_close(batched.q[i], q_iteration(mdp, gamma).q)


def test_dense_round_trip_and_probability_check():
    mdp, P, _ = random_mdp(seed=2)
    P2, _ = mdp.dense()
    torch.testing.assert_close(P2, P)
    bad = P.clone()
    bad[0, 0, 0] += 0.5
    with pytest.raises(ConfigError, match=r"\(state 0, action 0\) sum to"):
        FiniteMDP.from_dense(bad, torch.zeros_like(P), torch.zeros(5, dtype=torch.bool))


def test_fuzzy_partition_interpolates_linearly():
    fuzzy = FuzzyGrid([0.0, 0.0], [1.0, 2.0], [3, 5])
    x = torch.rand(100, 2) * torch.tensor([1.0, 2.0])
    phi = fuzzy(x)
    torch.testing.assert_close(phi.sum(-1), torch.ones(100))
    theta = torch.randn(fuzzy.num_features)
    cores = torch.cartesian_prod(torch.linspace(0, 1, 3), torch.linspace(0, 2, 5))
    plane = cores @ torch.tensor([2.0, -1.0]) + 0.5
    torch.testing.assert_close(phi @ plane, x @ torch.tensor([2.0, -1.0]) + 0.5, atol=1e-5, rtol=0)
    assert (fuzzy(cores) == torch.eye(15)).all()
    assert theta.shape == (15,)


def test_fuzzy_core_power_packs_the_cores_near_the_middle_and_stays_a_partition():
    fuzzy = FuzzyGrid([-2.0, 0.0], [2.0, 2.0], [5, 3], core_power=[2.0, 1.0])
    # u = -1, -0.5, 0, 0.5, 1 -> c = 2 sign(u) u^2 = -2, -0.5, 0, 0.5, 2
    assert fuzzy.cores_0.tolist() == [-2.0, -0.5, 0.0, 0.5, 2.0]
    cores = torch.cartesian_prod(fuzzy.cores_0, fuzzy.cores_1)
    assert (fuzzy(cores) == torch.eye(15)).all()
    x = torch.rand(200, 2) * torch.tensor([4.0, 2.0]) - torch.tensor([2.0, 0.0])
    phi = fuzzy(x)
    assert (phi >= 0).all()
    torch.testing.assert_close(phi.sum(-1), torch.ones(200))
    plane = cores @ torch.tensor([2.0, -1.0]) + 0.5  # piecewise-linear hats reproduce a plane exactly
    torch.testing.assert_close(phi @ plane, x @ torch.tensor([2.0, -1.0]) + 0.5, atol=1e-5, rtol=0)
    # between the cores at 0 and 0.5 the memberships of dimension 0 are 0.6 / 0.4 at x = 0.2
    row = fuzzy(torch.tensor([[0.2, 0.0]]))[0].reshape(5, 3)[:, 0]
    torch.testing.assert_close(row, torch.tensor([0.0, 0.0, 0.6, 0.4, 0.0]))
    even = FuzzyGrid([0.0, 0.0], [1.0, 2.0], [3, 5])
    assert (FuzzyGrid([0.0, 0.0], [1.0, 2.0], [3, 5], core_power=1.0)(x) == even(x)).all()
    with pytest.raises(ConfigError, match="core_power must be a number > 0"):
        FuzzyGrid([0.0, 0.0], [1.0, 1.0], 3, core_power=[2.0, 0.0])


def test_rbf_grid_peaks_and_wraps_periodic_dimensions():
    rbf = RBFGrid([-math.pi, -8.0], [math.pi, 8.0], [8, 5], periodic=[0])
    phi = rbf(rbf.centers)
    assert torch.allclose(phi.diagonal(), torch.ones(40))
    near_plus = rbf(torch.tensor([[math.pi - 1e-4, 0.0]]))
    near_minus = rbf(torch.tensor([[-math.pi + 1e-4, 0.0]]))
    torch.testing.assert_close(near_plus, near_minus, atol=1e-3, rtol=0)
    normalized = RBFGrid([0.0], [1.0], 4, normalized=True)
    torch.testing.assert_close(normalized(torch.rand(9, 1)).sum(-1), torch.ones(9))


def test_tile_coding_for_the_maze_activates_one_x_and_one_y_tile():
    cmac = TileCoding([-0.5, -0.5], [50.5, 50.5], 51, [[0], [1]])
    cells = torch.tensor([[0.0, 0.0], [50.0, 7.0], [3.0, 50.0]])
    assert cmac.active_indices(cells).tolist() == [[0, 51], [50, 58], [3, 101]]
    assert cmac.num_features == 102 and [len(g) for g in cmac.groups] == [51, 51]
    assert (Normalized(cmac)(cells) == 0.5 * cmac(cells)).all()
    offset = TileCoding([0.0], [1.0], 4, tilings=2)
    assert offset.active_indices(torch.tensor([[0.2]])).tolist() == [[0, 5]]


def test_one_hot_linear_q_is_the_q_table():
    table = torch.randn(6, 2)
    q = LinearQ(OneHot(6), 2)
    q.set_theta(table)
    torch.testing.assert_close(q(torch.arange(6)), table)
    with pytest.raises(ConfigError, match="theta must have shape"):
        q.set_theta(torch.zeros(5, 2))


def test_feature_count_mismatch_is_a_clear_error():
    q = LinearQ(OneHot(6), 2)
    with pytest.raises(ConfigError, match="features have 4 entries but theta expects 6"):
        q.head(torch.ones(3, 4))
    with pytest.raises(ConfigError, match="observation must have last dimension 2"):
        FuzzyGrid([0, 0], [1, 1], 3)(torch.zeros(4, 3))


def test_softmax_trunk_gives_normalized_weights():
    trunk = MLPFeatures(3, (16, 8), output="softmax")
    w = trunk(torch.randn(10, 3))
    assert trunk.normalized and (w >= 0).all()
    torch.testing.assert_close(w.sum(-1), torch.ones(10))


@pytest.mark.parametrize("update", ["standard", "averaging"])
def test_one_sgd_step_on_the_loss_is_the_decks_update(update):
    features = Normalized(RBFGrid([0.0], [1.0], 5))
    q = LinearQ(features, 3, init="normal", init_std=1.0)
    theta0 = q.theta.detach().clone()
    loss = ApproxQLoss(
        TensorDictModule(q, ["observation"], ["action_value"]),
        gamma=0.9,
        update=update,
        delay_value=False,
        reduction="sum",
    )
    x, x_next = torch.tensor([[0.3]]), torch.tensor([[0.7]])
    batch = transition_batch(x, torch.tensor([1]), torch.tensor([0.5]), x_next, torch.tensor([False]))
    alpha = 0.1
    optimizer = torch.optim.SGD(loss.parameters(), lr=alpha)
    loss(batch)["loss_q"].backward()
    optimizer.step()
    phi, phi_next = features(x)[0], features(x_next)[0]
    y = 0.5 + 0.9 * (phi_next @ theta0).max()
    expected = theta0.clone()
    if update == "standard":
        expected[:, 1] += alpha * (y - phi @ theta0[:, 1]) * phi
    else:
        expected[:, 1] += alpha * (y - theta0[:, 1]) * phi
    params = dict(loss.named_parameters())
    theta = next(v for k, v in params.items() if k.endswith("theta"))
    torch.testing.assert_close(theta.detach(), expected, atol=1e-6, rtol=0)


def test_averaging_loss_rejects_unnormalized_features():
    q = LinearQ(RBFGrid([0.0], [1.0], 5), 2)
    with pytest.raises(ConfigError, match="needs normalized nonnegative features"):
        ApproxQLoss(q, gamma=0.9, update="averaging")


def test_sample_based_dp_reports_divergence_instead_of_raising():
    """Two states, phi = (1, 2), x1 -> x2 -> x2, rewards 0: T(theta) = 6 gamma theta / 5 for standard DP."""
    mdp = FiniteMDP.deterministic(torch.tensor([[1], [1]]), torch.zeros(2, 1), torch.tensor([False, False]))
    features = torch.tensor([[1.0], [2.0]])
    standard = sample_based_q_iteration(
        mdp, features, 0.99, update="standard", theta0=torch.ones(1, 1), bound=1e6, max_iterations=1000
    )
    assert bool(standard.diverged) and not bool(standard.converged)
    growth = math.log(1e6) / math.log(6 * 0.99 / 5)
    assert abs(int(standard.diverged_at) - growth) <= 2
    averaging = sample_based_q_iteration(
        mdp,
        torch.ones(2, 1),
        0.99,
        update="averaging",
        theta0=torch.ones(1, 1),
        max_iterations=5000,
        tol=1e-8,
    )
    assert bool(averaging.converged) and not bool(averaging.diverged)


def test_synchronous_standard_sweep_oscillates_where_in_place_converges():
    mdp, cells = maze_mdp("empty", size=11)
    cmac = Normalized(TileCoding([-0.5, -0.5], [10.5, 10.5], 11, [[0], [1]]))
    phi = cmac(cells.float())
    sync = sample_based_q_iteration(mdp, phi, 0.0, update="standard", sweep="synchronous", max_iterations=200)
    in_place = sample_based_q_iteration(
        mdp, phi, 0.0, update="standard", groups=cmac.groups, max_iterations=200
    )
    assert not bool(sync.converged) and bool(in_place.converged)
    torch.testing.assert_close(in_place.q[mdp.nonterminal], torch.full((120, 4), -1.0), atol=1e-5, rtol=0)


def test_envs_have_valid_specs_and_batch():
    for env in (
        CleaningRobotEnv(batch_size=4),
        MazeEnv("wall", batch_size=3),
        DivergenceEnv(batch_size=2),
        make_env("pendulum", batch_size=8),
        make_env("dc_motor_pendulum", batch_size=2),
    ):
        check_env_specs(env)


def test_cleaning_robot_transitions_and_rewards():
    env = CleaningRobotEnv(batch_size=4)
    td = env.reset(TensorDict(state=torch.tensor([1, 4, 2, 3]), batch_size=[4]), set_state=True)
    td["action"] = torch.tensor([0, 1, 1, 0])
    out = env.step(td)["next"]
    assert out["state"].tolist() == [0, 5, 3, 2]
    assert out["reward"].squeeze(-1).tolist() == [1.0, 5.0, 0.0, 0.0]
    assert out["terminated"].squeeze(-1).tolist() == [True, True, False, False]


def test_maze_walls_and_borders_keep_the_robot_in_place():
    mdp, cells = maze_mdp("wall")
    index = {tuple(c): i for i, c in enumerate(cells.tolist())}
    left_of_wall = index[(24, 5)]
    assert mdp.next_state[left_of_wall, 1, 0] == left_of_wall  # East into the wall
    corner = index[(0, 0)]
    assert mdp.next_state[corner, 2, 0] == corner and mdp.next_state[corner, 3, 0] == corner
    assert (25, 5) not in index and mdp.num_states == 51 * 51 - 41


def test_bad_inputs_name_the_argument_and_allowed_values():
    mdp, _, _ = random_mdp()
    with pytest.raises(ConfigError, match=r"gamma must be in \[0, 1\], got 1.5"):
        q_iteration(mdp, 1.5)
    with pytest.raises(ConfigError, match="alpha must be > 0"):
        from rltorch.learning import learn_online

        learn_online(CleaningRobotEnv(batch_size=2), OneHot(6), gamma=0.5, alpha=0.0, num_steps=1)
    with pytest.raises(ConfigError, match=r"maze layout 'spiral' is unknown; allowed: \['empty', 'wall'\]"):
        maze_mdp("spiral")
    env = CleaningRobotEnv(batch_size=2)
    td = env.reset()
    td["action"] = torch.tensor([0, 2])
    with pytest.raises(ConfigError, match=r"action must be in 0..1"):
        env.step(td)
    with pytest.raises(ConfigError, match="env 'mountain' is unknown; available"):
        make_env("mountain")
    with pytest.raises(ConfigError, match="exploration.schedule='cosine' is not one of"):
        EpsilonSchedule("cosine")


def test_action_grid_includes_the_bounds_and_checks_indices():
    grid = action_grid([-2.0], [2.0], 5)
    assert grid.squeeze(-1).tolist() == [-2.0, -1.0, 0.0, 1.0, 2.0]
    assert action_grid([-1.0, 0.0], [1.0, 1.0], [3, 2]).shape == (6, 2)
    from torchrl.envs import TransformedEnv

    env = TransformedEnv(make_env("pendulum", batch_size=2), ActionGrid(5))
    check_env_specs(env)
    td = env.reset()
    td["action"] = torch.tensor([0, 4])
    assert env.step(td)["next", "state"].shape == (2, 2)
    td["action"] = torch.tensor([0, 5])
    with pytest.raises(ConfigError, match=r"action must be in 0..4"):
        env.step(td)


def test_epsilon_schedules_and_random_tie_breaking():
    assert EpsilonSchedule("linear", 1.0, 0.1, 10)(5) == pytest.approx(0.55)
    assert EpsilonSchedule("glie", 0.5, 0.0, 100)(100) == pytest.approx(0.25)
    assert EpsilonSchedule("exponential", 1.0, 0.01, 10)(20) == pytest.approx(0.01)
    picks = greedy_action(torch.zeros(4000, 2), torch.Generator().manual_seed(0))
    assert 0.45 < picks.float().mean() < 0.55


def test_identity_features_for_the_divergence_example():
    phi = IdentityFeatures(1)(torch.tensor([[0.5], [1.0]]))
    assert phi.squeeze(-1).tolist() == [0.5, 1.0]


def test_per_parameter_reduction_steps_each_head_entry_toward_its_weighted_batch_mean():
    """theta_{i,a} <- (1 - alpha) theta_{i,a} + alpha sum_b w_ib y_b / sum_b w_ib over samples with a_b = a."""
    features = Normalized(RBFGrid([0.0], [1.0], 4))
    q = LinearQ(features, 2, init="normal", init_std=1.0)
    theta0 = q.theta.detach().clone()
    loss = ApproxQLoss(q, gamma=0.0, update="averaging", delay_value=False, reduction="per_parameter")
    x = torch.rand(32, 1)
    action = torch.randint(2, (32,))
    reward = torch.randn(32)
    batch = transition_batch(x, action, reward, x, torch.ones(32, dtype=torch.bool))
    alpha = 0.3
    optimizer = torch.optim.SGD(loss.parameters(), lr=alpha)
    loss(batch)["loss_q"].backward()
    optimizer.step()
    w = features(x)
    expected = theta0.clone()
    for a in range(2):
        mask = action == a
        mean = (w[mask] * reward[mask, None]).sum(0) / w[mask].sum(0)
        expected[:, a] = (1 - alpha) * theta0[:, a] + alpha * mean
    theta = next(v for k, v in loss.named_parameters() if k.endswith("theta"))
    torch.testing.assert_close(theta.detach(), expected, atol=1e-5, rtol=0)
    with pytest.raises(ConfigError, match="per_parameter' applies to update='averaging' only"):
        ApproxQLoss(q, gamma=0.0, update="standard", reduction="per_parameter")


def test_learn_online_refuses_a_theta0_of_the_wrong_shape():
    from rltorch.approximators import OneHot
    from rltorch.envs import CleaningRobotEnv
    from rltorch.errors import ConfigError
    from rltorch.learning import learn_online

    env = CleaningRobotEnv(batch_size=2, start_states=(2, 3))
    with pytest.raises(ConfigError, match=r"theta0 must broadcast to \(2, 6, 2\)"):
        learn_online(env, OneHot(6), gamma=0.5, alpha=0.2, num_steps=10, theta0=torch.zeros(5, 2))
