"""Shifting preferences: schedules switch at the right steps, standard PPO switches policy,
and the look-ahead counts regions as docs/spec.md §4.5 says."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fixed_action_params  # noqa: E402

import gpbppo
from gpbppo.evaluation.scenarios import (
    draw_sequences,
    lookahead_preference,
    region_mix,
    region_preferences,
    region_shift_episodes,
    shift_schedule,
    time_shift_rewards,
    validate_region_preferences,
)
from gpbppo.networks import ActorCritic, init_params
from gpbppo.preferences import SELECTED_PREFERENCES


@pytest.fixture(scope="module")
def setup():
    env, params = gpbppo.make("gather-2obj")
    network = ActorCritic(num_actions=8, num_objectives=2)
    net_params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    return env, params, network, net_params


@pytest.mark.parametrize(
    "period, horizon, count", [(15, 30, 2), (10, 30, 3), (6, 30, 5), (8, 40, 5), (20, 40, 2)]
)
def test_shift_schedule_switches_exactly_every_period(period, horizon, count):
    seq = np.eye(2)[np.arange(count) % 2]
    prefs, index = shift_schedule(seq, period, horizon)
    assert prefs.shape == (horizon, 2)
    changes = np.flatnonzero(np.diff(index)) + 1
    np.testing.assert_array_equal(changes, np.arange(period, horizon, period)[: count - 1])
    assert index[-1] == count - 1


def test_draw_sequences_from_candidates_without_repeats():
    candidates = np.asarray(SELECTED_PREFERENCES[2])
    seqs = draw_sequences(candidates, 5, 3, seed=0)
    assert seqs.shape == (3, 5, 2)
    for seq in seqs:
        assert all(any(np.allclose(p, c) for c in candidates) for p in seq)
        assert not any(np.allclose(a, b) for a, b in zip(seq[:-1], seq[1:], strict=True))


def test_standard_ppo_switches_policy_at_the_schedule(setup):
    env, params, network, net_params = setup
    stack = jax.tree.map(
        lambda a, b: jnp.stack([a, b]),
        fixed_action_params(net_params, 0),
        fixed_action_params(net_params, 3),
    )
    prefs, index = shift_schedule(np.array([[1.0, 0.0], [0.0, 1.0]]), 4, 10)
    _, actions = time_shift_rewards(
        network, stack, env, params, prefs, index, 6, jax.random.PRNGKey(0), greedy=True
    )
    np.testing.assert_array_equal(actions, np.broadcast_to([0] * 4 + [3] * 6, (6, 10)))


def test_lookahead_with_l1_uses_only_the_regions_own_preferences(setup):
    env, params, network, net_params = setup
    result = region_shift_episodes(
        network,
        net_params,
        env,
        params,
        region_preferences("gather-2obj"),
        np.array([0.5, 0.5]),
        horizon=30,
        num_rollouts=5,
        length=1,
        num_episodes=20,
        key=jax.random.PRNGKey(0),
    )
    used = {tuple(p) for p in result.preferences.reshape(-1, 2).round(6)}
    assert used <= {(1.0, 0.0), (0.0, 1.0)}
    assert result.distinct_preferences() == 2


def test_lookahead_weights_are_multiples_of_one_over_m_times_l(setup):
    env, params, network, net_params = setup
    _, state = env.reset(jax.random.PRNGKey(3), params)
    for length, expected_max in ((5, 26), (10, 51)):
        keys = jax.random.split(jax.random.PRNGKey(1), 64)
        prefs = jax.vmap(
            lambda k, length=length: lookahead_preference(
                network,
                net_params,
                env,
                params,
                jnp.asarray(region_preferences("gather-2obj")),
                state,
                jnp.array([0.5, 0.5]),
                k,
                5,
                length,
            )
        )(keys)
        scaled = np.asarray(prefs[:, 0]) * 5 * length
        np.testing.assert_allclose(scaled, np.round(scaled), atol=1e-4)
        np.testing.assert_allclose(np.asarray(prefs).sum(1), 1.0, atol=1e-6)
        assert len(np.unique(np.round(scaled))) <= expected_max


def test_lookahead_counts_match_figure_5_4_example():
    # 14 visits to a [1,0] region and 11 to a [0,1] region give [0.56, 0.44]
    region_prefs = jnp.array([[1.0, 0.0], [0.0, 1.0]])
    mixed = region_mix(jnp.array([14.0, 11.0]), region_prefs)
    np.testing.assert_allclose(mixed, [0.56, 0.44], rtol=1e-6)
    # visits to one region only give that region's preference; the mix stays on the simplex
    np.testing.assert_allclose(region_mix(jnp.array([0.0, 5.0]), region_prefs), [0.0, 1.0])
    three = jnp.array([[1.0, 0.0, 0.0], [0.2, 0.3, 0.5], [0.0, 0.0, 1.0]])
    mixed = region_mix(jnp.array([1.0, 2.0, 1.0]), three)
    np.testing.assert_allclose(mixed, [0.35, 0.15, 0.5], rtol=1e-6)


def test_region_episode_bookkeeping(setup):
    env, params, network, net_params = setup
    result = region_shift_episodes(
        network,
        net_params,
        env,
        params,
        region_preferences("gather-2obj"),
        np.array([0.5, 0.5]),
        horizon=30,
        num_rollouts=5,
        length=5,
        num_episodes=16,
        key=jax.random.PRNGKey(2),
    )
    # per-region rewards add up to the objective rewards
    np.testing.assert_allclose(result.region_rewards.sum(1), result.rewards.sum(1))
    # every episode starts with 6 items of each objective spread over the regions
    np.testing.assert_allclose(result.initial_items.sum(1), 6.0)
    ratio = result.collection_ratio()
    assert ratio.shape == (2, 2) and ((ratio >= 0) & (ratio <= 1)).all()
    # with one-hot region preferences the return counts region-matching collections only
    matching = result.region_rewards[:, 0, 0] + result.region_rewards[:, 1, 1]
    np.testing.assert_allclose(result.returns, matching, atol=1e-5)
    assert (result.transitions >= 0).all() and result.transitions.max() <= 30


def test_region_preferences_are_scenario_data():
    np.testing.assert_array_equal(region_preferences("gather-2obj-v0"), np.eye(2))
    np.testing.assert_array_equal(region_preferences("gather-3obj"), np.eye(3))
    with pytest.raises(ValueError, match="no preset region preferences"):
        region_preferences("deep-sea-treasure-v0")
    _, params = gpbppo.make("gather-2obj")
    assert not hasattr(params, "region_preferences")


@pytest.mark.parametrize(
    "prefs, message",
    [
        (((1.0, 0.0),), r"region_preferences has shape \(1, 2\), expected \(2, 2\)"),
        (((1.0, 0.0), (0.6, 0.6)), "region 1 preference"),
        (((1.0, 0.0), (np.nan, 1.0)), "region 1 preference"),
    ],
)
def test_region_preferences_are_validated(setup, prefs, message):
    env, params, network, net_params = setup
    with pytest.raises(ValueError, match=message):
        validate_region_preferences(prefs, params.region_map, env.num_objectives)
    with pytest.raises(ValueError, match=message):
        region_shift_episodes(
            network,
            net_params,
            env,
            params,
            prefs,
            np.array([0.5, 0.5]),
            5,
            2,
            1,
            2,
            jax.random.PRNGKey(0),
        )


def test_region_shift_scores_with_the_given_region_preferences(setup):
    env, params, network, net_params = setup
    prefs = np.array([[0.7, 0.3], [0.2, 0.8]], np.float32)
    result = region_shift_episodes(
        network,
        net_params,
        env,
        params,
        prefs,
        np.array([0.5, 0.5]),
        30,
        5,
        1,
        8,
        jax.random.PRNGKey(4),
    )
    # with L = 1 the agent acts under its region's preference, and each item collected in
    # region r scores w_r
    used = {tuple(p) for p in result.preferences.reshape(-1, 2).round(6)}
    assert used <= {tuple(p) for p in prefs.round(6)}
    expected = np.einsum("erk,rk->e", result.region_rewards, prefs)
    np.testing.assert_allclose(result.returns, expected, atol=1e-5)
