"""The lectures' results, asserted as numbers (deck 000: cleaning robot; deck 001: bias, divergence, maze)."""

import pytest
import torch

from rltorch import lectures
from rltorch.envs import cleaning_robot_mdp, divergence_threshold

Q_STAR = torch.tensor([[0.0, 0.0], [1.0, 0.625], [0.5, 1.25], [0.625, 2.5], [1.25, 5.0], [0.0, 0.0]])


def test_q_iteration_gives_the_optimal_cleaning_robot_q_table():
    result = lectures.cleaning_robot_optimum(0.5)
    torch.testing.assert_close(result.q, Q_STAR)
    assert result.policy[1:5].tolist() == [0, 1, 1, 1]  # h*(1) = -1, h*(2..4) = +1
    assert bool(result.converged)


def test_q_learning_learns_the_optimal_policy_and_q_star():
    result = lectures.cleaning_robot_learning("q_learning", num_steps=3000, learners=32)
    q = result.q_table(torch.arange(6))
    assert (q.argmax(-1)[:, 1:5] == Q_STAR.argmax(-1)[1:5]).all()
    assert (q.mean(0) - Q_STAR).abs().max() < 0.1
    assert (q[:, 2:5] - Q_STAR[2:5]).abs().max() < 0.02  # the states the robot visits most
    assert (result.episodes > 100).all()


def test_sarsa_learns_the_optimal_greedy_policy_and_an_on_policy_q():
    """SARSA with constant eps = 0.3 learns the value of exploring, not Q*.

    Its constant-alpha estimates also carry a correlation bias (the update of Q(4, -1) follows the
    update of Q(3, +1) toward the low Q(4, -1)), so they sit near, not at, the expected-SARSA
    fixed point; each is closer to that on-policy value than to Q*.
    """
    result = lectures.cleaning_robot_learning("sarsa", num_steps=3000, learners=32)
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
    assert values["averaging"] == pytest.approx(5 / 3, abs=1e-6)
    fixed_point = (1 - 5 / 3) * 0.5 + (2 - 5 / 3) * 1
    assert fixed_point == pytest.approx(0.0)


@pytest.mark.parametrize("gamma, h", [(0.9, 10.0), (0.9, 2.5), (0.6, 10.0), (0.8, 10.0), (1.0, 3.0)])
def test_divergence_happens_exactly_where_the_deck_says(gamma, h):
    rows = lectures.divergence_experiment(gammas=(gamma,), hs=(h,), runs=32, num_steps=3000)
    by_update = {row.update: row for row in rows}
    must_diverge = h > divergence_threshold(gamma)
    if must_diverge:
        assert by_update["standard"].diverged_fraction >= 0.9
    else:
        assert by_update["standard"].diverged_fraction == 0.0
        assert by_update["standard"].max_abs_theta < 2.0
    assert by_update["averaging"].diverged_fraction == 0.0
    assert by_update["averaging"].max_abs_theta <= 1.0 + 1e-6


def test_divergence_threshold_formula():
    assert divergence_threshold(0.9) == pytest.approx(5.0)
    assert divergence_threshold(0.6) == pytest.approx(20.0)
    assert divergence_threshold(0.5) == float("inf")


def test_maze_discount_sweep_matches_the_deck():
    gammas = torch.tensor([0.0, 0.3, 0.6, 0.8, 1.0])
    sweep = lectures.maze_discount_sweep(gammas, max_iterations=6000)
    standard, averaging = sweep["standard"], sweep["averaging"]
    assert standard["mae"][0] < 1e-6 and averaging["mae"][0] < 1e-6  # gamma = 0: both exact
    assert standard["mae"][-1] < 5e-3  # gamma = 1: standard DP is perfect
    assert averaging["mae"][-1] > 100.0  # averaging: a large error
    assert (averaging["mae"][1:4] < standard["mae"][1:4]).all()  # in between: averaging slightly better
    assert (averaging["mae"][1:4] > 0.5 * standard["mae"][1:4]).all()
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
    assert int(steps["optimal"]) < 1000 * starts
    for update in ("standard", "averaging"):
        assert int(steps["optimal"]) <= int(steps[update][0]) <= 1000 * starts
