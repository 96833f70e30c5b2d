"""The lectures' results, asserted as numbers (deck 000: cleaning robot; deck 001: bias, divergence, maze)."""

import pytest
import torch

from rltorch import lectures
from rltorch.envs import cleaning_robot_mdp, divergence_threshold
from rltorch.envs.divergence import STATE_VALUES, divergence_mdp
from rltorch.envs.maze import layout_grid
from rltorch.errors import ConfigError
from rltorch.learning import online_value_iteration
from rltorch.planning import q_iteration

Q_STAR = torch.tensor([[0.0, 0.0], [1.0, 0.625], [0.5, 1.25], [0.625, 2.5], [1.25, 5.0], [0.0, 0.0]])


def test_q_iteration_gives_the_optimal_cleaning_robot_q_table():
    result = lectures.cleaning_robot_optimum(0.5)
    torch.testing.assert_close(result.q, Q_STAR)
    assert result.policy[1:5].tolist() == [0, 1, 1, 1]  # h*(1) = -1, h*(2..4) = +1
    assert bool(result.converged)


@pytest.mark.slow
def test_q_learning_learns_the_optimal_policy_and_q_star():
    result = lectures.cleaning_robot_learning("q_learning", num_steps=3000, learners=32)
    q = result.q_table(torch.arange(6))
    assert (q.argmax(-1)[:, 1:5] == Q_STAR.argmax(-1)[1:5]).all()
    assert (q.mean(0) - Q_STAR).abs().max() < 0.1
    assert (q[:, 2:5] - Q_STAR[2:5]).abs().max() < 0.02  # the states the robot visits most
    assert (result.episodes > 100).all()


@pytest.mark.slow
def test_sarsa_learns_the_optimal_greedy_policy_and_an_on_policy_q():
    """SARSA with constant eps = 0.3 learns the value of exploring, not Q*.

    Its constant-alpha estimates also carry a correlation bias (the update of Q(4, -1) follows the
    update of Q(3, +1) toward the low Q(4, -1)), so they sit near, not at, the expected-SARSA
    fixed point; each is closer to that on-policy value than to Q*.
    """
    result = lectures.cleaning_robot_learning("sarsa", num_steps=1500, learners=32)
    q = result.q_table(torch.arange(6))
    q_eps = lectures.epsilon_greedy_fixed_point(cleaning_robot_mdp(), 0.5, 0.3)
    assert (q.argmax(-1)[:, 1:5] == Q_STAR.argmax(-1)[1:5]).float().mean() > 0.95
    mean = q.mean(0)[1:5]
    differs = (Q_STAR[1:5] - q_eps[1:5]).abs() > 0.05
    assert ((mean - q_eps[1:5]).abs() < (mean - Q_STAR[1:5]).abs())[differs].all()
    assert (mean - q_eps[1:5]).abs().max() < 0.2


def test_averaging_bias_example_standard_two_averaging_five_thirds():
    values = lectures.averaging_bias_example()
    assert values["standard"] == pytest.approx(2.0, abs=1e-6)
    assert values["averaging"] == pytest.approx(5 / 3, abs=1e-6)  # the deck's number: raw phi as weights
    assert values["averaging_normalized"] == pytest.approx(1.5, abs=1e-6)  # phi_bar = 1: the plain mean
    fixed_point = (1 - 5 / 3) * 0.5 + (2 - 5 / 3) * 1
    assert fixed_point == pytest.approx(0.0)


FAR_FROM_THE_THRESHOLD = [(0.9, 10.0), (0.9, 2.5), (0.6, 10.0), (0.8, 10.0), (1.0, 3.0)]


@pytest.mark.slow
def test_divergence_far_from_the_threshold():
    """Five (gamma, h) cells, 32 runs each, in one batch: standard diverges above h*, averaging never."""
    gammas = sorted({gamma for gamma, _ in FAR_FROM_THE_THRESHOLD})
    hs = sorted({h for _, h in FAR_FROM_THE_THRESHOLD})
    rows = lectures.divergence_experiment(gammas=gammas, hs=hs, runs=32, num_steps=3000)
    by_cell = {(row.gamma, row.h, row.update): row for row in rows}
    for gamma, h in FAR_FROM_THE_THRESHOLD:
        standard, averaging = by_cell[gamma, h, "standard"], by_cell[gamma, h, "averaging"]
        must_diverge = h > lectures.divergence_threshold_exact(gamma, 0.2)
        assert must_diverge == (h > divergence_threshold(gamma)), (gamma, h)  # far from both
        if must_diverge:
            assert standard.diverged_fraction >= 0.9, standard
        else:
            assert standard.diverged_fraction == 0.0, standard
            assert standard.max_abs_theta < 2.0, standard
        assert averaging.diverged_fraction == 0.0, averaging
        assert averaging.max_abs_theta <= 1.0 + 1e-6, averaging


def test_a_batch_of_settings_runs_each_as_its_own_call_would():
    """online_value_iteration with per-run gamma, alpha and behaviour: each slice of the batch
    follows the update of its own setting (the batch's randomness differs, the law does not), and
    a single cell through the batched path is bit-identical to the scalar call."""
    mdp, features = divergence_mdp(), STATE_VALUES.unsqueeze(-1)
    one = online_value_iteration(mdp, features, gamma=0.9, alpha=0.2, num_steps=200, runs=8, seed=3)
    same = online_value_iteration(
        mdp,
        features,
        gamma=torch.full((8,), 0.9),
        alpha=torch.full((8,), 0.2),
        num_steps=200,
        behaviour=torch.full((8, 10), 0.1),
        runs=8,
        seed=3,
    )
    assert torch.equal(one.theta, same.theta) and torch.equal(one.max_abs_theta, same.max_abs_theta)
    # gamma = 0 and alpha = 1 on s = 1 (always leaving to it): theta = 0 after the first visit
    mixed = online_value_iteration(
        mdp,
        features,
        gamma=torch.tensor([0.9, 0.0]),
        alpha=torch.tensor([1e-9, 1.0]),
        num_steps=50,
        behaviour=torch.stack(
            [torch.full((10,), 0.1), torch.nn.functional.one_hot(torch.tensor(9), 10).float()]
        ),
        runs=2,
        seed=0,
    )
    assert mixed.theta[0].item() == pytest.approx(1.0, abs=1e-5) and mixed.theta[1].item() == 0.0
    with pytest.raises(ConfigError, match=r"gamma must be a number or a tensor of shape \(2,\)"):
        online_value_iteration(mdp, features, gamma=torch.zeros(3), alpha=0.2, num_steps=1, runs=2)
    with pytest.raises(ConfigError, match=r"behaviour must be a distribution .* got \(3, 10\)"):
        online_value_iteration(
            mdp, features, gamma=0.9, alpha=0.2, num_steps=1, runs=2, behaviour=torch.full((3, 10), 0.1)
        )


def test_divergence_threshold_formula():
    assert divergence_threshold(0.9) == pytest.approx(5.0)
    assert divergence_threshold(0.6) == pytest.approx(20.0)
    assert divergence_threshold(0.5) == float("inf")
    exact = lectures.divergence_threshold_exact
    assert exact(0.9, 0.2) == pytest.approx(5.6894, abs=1e-4)  # log(1 / 0.8) / log(1.04)
    assert exact(1.0, 0.2) == pytest.approx(4.5735, abs=1e-4)
    assert exact(0.9, 1e-6) == pytest.approx(divergence_threshold(0.9), rel=1e-5)  # the deck's limit
    for gamma in (0.6, 0.8, 0.9, 1.0):
        for alpha in (0.05, 0.2, 0.5):
            assert exact(gamma, alpha) > divergence_threshold(gamma) + alpha  # above the mean's threshold too
    assert exact(0.5, 0.2) == float("inf")


@pytest.mark.slow
@pytest.mark.parametrize("gamma, alpha", [(0.9, 0.2), (1.0, 0.2), (0.9, 0.5)])
def test_divergence_on_both_sides_of_the_exact_threshold(gamma, alpha):
    """2 % below h* log theta decays in the mean over runs, 2 % above it grows, at the exact rate.

    The point below lies above the deck's 1 / (0.5 gamma - 0.25), which calls it divergent.
    """
    threshold = lectures.divergence_threshold_exact(gamma, alpha)
    below, above = 0.98 * threshold, 1.02 * threshold
    assert divergence_threshold(gamma) + alpha < below
    rates = lectures.divergence_growth_rates(
        [(gamma, below, alpha), (gamma, above, alpha)], runs=512, num_steps=2000
    )
    for rate, sign in zip(rates, (-1, 1), strict=True):
        assert sign * rate["exact"] > 0 and sign * rate["measured"] > 0
        assert rate["measured"] == pytest.approx(rate["exact"], rel=0.35)
        assert rate["hit_bound"] == 0.0


@pytest.mark.slow
def test_maze_discount_sweep_matches_the_deck():
    gammas = torch.tensor([0.0, 0.3, 0.6, 0.8, 1.0])
    sweep = lectures.maze_discount_sweep(gammas, max_iterations=6000)
    standard, averaging = sweep["standard"], sweep["averaging"]
    assert standard["mae"][0] < 1e-6 and averaging["mae"][0] < 1e-6  # gamma = 0: both exact
    assert standard["mae"][-1] < 5e-3  # gamma = 1: standard DP is perfect
    assert averaging["mae"][-1] > 100.0  # averaging: a large error
    assert (averaging["mae"][1:4] < standard["mae"][1:4]).all()  # in between: averaging slightly better
    assert (averaging["mae"][1:4] > 0.5 * standard["mae"][1:4]).all()
    assert (standard["mse"][1:4] < averaging["mse"][1:4]).all()  # the squared error orders them the other way
    assert not standard["diverged"].any() and not averaging["diverged"].any()


def test_averaging_dp_converges_to_the_same_function_from_any_initialisation():
    rows = lectures.maze_init_sensitivity(0.5, scales=(100.0, 10000.0), draws=3, max_iterations=2000)
    averaging = [r for r in rows if r["update"] == "averaging"]
    assert all(r["converged"] == r["draws"] for r in averaging)
    assert max(r["spread_between_draws"] for r in averaging) < 1e-3


def test_wall_maze_greedy_policies_reach_the_goal():
    steps = lectures.wall_maze_steps(torch.tensor([0.9]))
    problem = lectures.maze_problem("wall")
    starts = int(problem.mdp.nonterminal.sum())
    assert layout_grid("wall")[1] == (38, 25) and starts == 2559
    assert int(steps["optimal"]) == 100_741
    for update in ("standard", "averaging"):
        assert int(steps["optimal"]) <= int(steps[update][0]) <= 1000 * starts


@pytest.mark.slow
def test_planners_run_in_float64_below_float32_resolution():
    optimum = q_iteration(cleaning_robot_mdp(), 0.5, dtype=torch.float64)
    assert optimum.q.dtype == torch.float64
    torch.testing.assert_close(optimum.q, Q_STAR.double())
    problem = lectures.maze_problem("empty")
    v_star = q_iteration(problem.mdp, 1.0, max_iterations=10_000, dtype=torch.float64).values
    errors = {}
    for dtype in (torch.float32, torch.float64):
        result = problem.plan(1.0, "standard", tol=0.0, max_iterations=3200, dtype=dtype)
        assert result.theta.dtype == dtype and result.q.dtype == dtype
        errors[dtype] = float(lectures.value_error(problem, result.q.double(), v_star))
    assert errors[torch.float32] > 1e-5  # float32's floor for values ~ -100
    assert errors[torch.float64] < 1e-6
