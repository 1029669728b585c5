"""The paired fraction of the optimum (docs/spec.md §5.3): the ratio-of-means estimator and
its delta-method standard error on hand-made numbers and against a simulation, and the
optimum of the very episodes an evaluation played."""

from types import SimpleNamespace

import jax
import numpy as np
import pytest
from conftest import reading_policy

from gpbppo.envs.kinds import EnvKind
from gpbppo.evaluation.optimum import OptimalPlans, evaluation_reset_keys, optimum_of_episodes
from gpbppo.evaluation.paired import evaluation_optimum, paired_fraction, paired_summary
from gpbppo.evaluation.rollout import EpisodeResults, evaluate


def test_paired_fraction_on_hand_made_numbers():
    returns = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]])
    optima = np.array([[2.0, 2.0, 4.0], [4.0, 4.0, 4.0]])
    paired = paired_fraction(returns, optima)
    # row 0: R = 6 / 8; residuals y - R x = (-0.5, 0.5, 0); se = sqrt(0.5 / (3 * 2)) / (8 / 3)
    # row 1: y = x / 2 on every episode: no residual, no error
    np.testing.assert_allclose(paired.fraction, [0.75, 0.5])
    np.testing.assert_allclose(paired.std_error, [np.sqrt(0.5 / 6) * 3 / 8, 0.0], atol=1e-15)
    one = paired_fraction(returns[0], optima[0])  # one row as (E,)
    np.testing.assert_allclose(one.fraction, [0.75])


def test_paired_fraction_is_the_ratio_of_means_not_the_mean_of_ratios():
    returns, optima = np.array([[1.0, 0.0, 3.0]]), np.array([[1.0, 0.0, 6.0]])
    # an episode of optimum 0 (nothing of value in reach) leaves the ratio of means defined
    assert paired_fraction(returns, optima).fraction[0] == pytest.approx(4 / 7)


def test_undefined_cases_are_nan_and_shapes_must_pair():
    paired = paired_fraction(np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]))
    assert np.isnan(paired.fraction[0]) and np.isnan(paired.std_error[0])
    assert paired.fraction[1] == 0.0 and paired.std_error[1] == 0.0
    single = paired_fraction(np.array([[1.0]]), np.array([[2.0]]))
    assert single.fraction[0] == 0.5 and np.isnan(single.std_error[0])  # one pair: no spread
    with pytest.raises(ValueError, match="pair episode by episode"):
        paired_fraction(np.zeros((2, 3)), np.zeros((2, 4)))


def test_standard_error_matches_the_spread_over_repeated_samples():
    """Over 4000 simulated evaluations of 200 paired episodes (optimum and return correlated,
    as a layout's luck moves both), the spread of the estimate is its standard error."""
    rng = np.random.default_rng(0)
    samples, n = 4000, 200
    optima = rng.integers(3, 7, (samples, n)).astype(float)
    returns = np.clip(0.9 * optima - rng.exponential(0.4, (samples, n)), 0, None)
    paired = paired_fraction(returns, optima)
    assert paired.fraction.std() == pytest.approx(paired.std_error.mean(), rel=0.05)
    unpaired = returns.std(1, ddof=1) / np.sqrt(n) / optima.mean(1)  # ignoring the pairing
    assert paired.std_error.mean() < 0.7 * unpaired.mean()


@pytest.fixture(scope="module")
def policy():
    return reading_policy(beta=1.0)


@pytest.mark.parametrize("first_index, horizon", [(0, None), (4, 10)])
def test_evaluation_optimum_is_that_of_the_episodes_played(policy, first_index, horizon):
    prefs = np.array([[0.7, 0.3], [0.0, 1.0]], np.float32)
    key = jax.random.PRNGKey(5)
    results = evaluate(policy, prefs, 24, key, horizon=horizon, first_index=first_index)
    plans = evaluation_optimum(policy, results, key, first_index=first_index, horizon=horizon)
    keys = evaluation_reset_keys(key, 2, 24, first_index)
    expected = optimum_of_episodes(
        policy.env, policy.env_params, keys, prefs[:, None], horizon=horizon
    )
    np.testing.assert_array_equal(plans.returns, expected.returns)
    assert plans.returns.shape == (2, 24)
    assert (results.returns <= plans.returns + 1e-6).all()  # no episode beats its optimum
    rows = paired_summary(results, plans)
    for p, row in enumerate(rows):
        assert row["preference"] == results.summary()[p]["preference"]
        assert row["optimum_mean"] == pytest.approx(plans.returns[p].mean())
        assert row["fraction_of_optimum"] == pytest.approx(
            results.returns[p].mean() / plans.returns[p].mean()
        )
        assert 0 <= row["fraction_of_optimum"] <= 1 + 1e-6
        assert row["fraction_of_optimum_se"] > 0
        np.testing.assert_allclose(row["items_mean"], results.objective_rewards[p].mean(0))
        np.testing.assert_allclose(row["optimum_items_mean"], plans.objective_counts[p].mean(0))
        np.testing.assert_allclose(
            row["items_to_last_gain_mean"], results.rewards_to_last_gain[p].mean(0)
        )
        assert (results.rewards_to_last_gain[p] <= results.objective_rewards[p]).all()
        reached = results.returns[p] >= plans.returns[p] - 1e-4
        assert row["optimal_share"] == pytest.approx(reached.mean())
    # other layouts (another first_index) give another optimum: the pairing is by episode
    other = evaluation_optimum(policy, results, key, first_index=first_index + 2, horizon=horizon)
    assert not np.array_equal(other.returns, plans.returns)


def test_optimal_share_counts_the_episodes_that_reach_their_own_optimum():
    """``optimal_share``: the episodes whose return is their optimum (up to float32 sums), not
    those above the mean optimum; a shortfall of one item's value is not optimal."""
    returns = np.array([[1.0, 0.7 + 0.2 + 0.1, 0.5, 2.0], [0.3, 0.3, 0.3, 0.3]], np.float32)
    results = EpisodeResults(np.eye(2), returns, np.zeros((2, 4, 2)))
    optimum = np.array([[1.0, 1.0, 0.8, 2.3], [0.3, 0.6, 0.3, 0.3]])
    plans = OptimalPlans(optimum, np.zeros((2, 4, 2), np.int32), np.zeros((2, 4, 1)), np.ones(2))
    rows = paired_summary(results, plans)
    assert [row["optimal_share"] for row in rows] == [0.5, 0.75]


def test_no_optimum_off_the_gathering_grids():
    host = SimpleNamespace(env_kind=EnvKind("four-room-v0", "host", False))
    results = EpisodeResults(np.eye(2), np.zeros((2, 3)), np.zeros((2, 3, 2)))
    assert evaluation_optimum(host, results, jax.random.PRNGKey(0)) is None


def test_summary_refuses_an_optimum_of_other_episodes(policy):
    results = evaluate(policy, [[0.5, 0.5]], 6, jax.random.PRNGKey(0))
    plans = evaluation_optimum(policy, results, jax.random.PRNGKey(0))
    short = evaluate(policy, [[0.5, 0.5]], 5, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="optimum of"):
        paired_summary(short, plans)
