"""The preference sweep (``evaluation.rollout.evaluate``): one compiled call over equal batches
plays the same episodes as the per-batch loop it replaced, for any batch size."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_NET

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import evaluation_episode_keys
from gpbppo.evaluation.rollout import batch_layout, evaluate
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.preferences import simplex_grid


@pytest.fixture(scope="module")
def policy():
    config = PPOConfig(env_id="gather-2obj", **SMALL_NET)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(3), ppo.env.observation_shape)
    return policy_from_params(config, params)


def per_batch_loop(policy, prefs, num_episodes, key, batch_size, first_index=0):
    """``(2, P, E, K)`` summed reward vectors, over the episode and up to its last gain, the way
    ``evaluate`` computed them before the one-call sweep: one ``run_episodes`` call per batch
    of ``batch_size``, the last padded."""
    total = len(prefs) * num_episodes
    flat_prefs = np.repeat(prefs, num_episodes, axis=0)
    episode_keys = evaluation_episode_keys(key, len(prefs), num_episodes, first_index)
    flat_keys = episode_keys.reshape(total, *episode_keys.shape[2:])
    actor = Actor(policy.network, policy.params)
    horizon = int(policy.env_params.max_steps)
    outputs = []
    for start in range(0, total, batch_size):
        index = np.minimum(np.arange(start, start + batch_size), total - 1)
        episodes = run_episodes(
            actor,
            policy.env,
            policy.env_params,
            Constant(jnp.asarray(flat_prefs[index])),
            flat_keys[index],
            horizon,
            preference_axis=0,
        )
        both = np.stack([episodes.objective_rewards, episodes.rewards_to_last_gain])
        outputs.append(both[:, : min(batch_size, total - start)])
    return np.concatenate(outputs, axis=1).reshape(2, len(prefs), num_episodes, -1)


def test_the_one_call_sweep_plays_the_per_batch_loops_episodes(policy):
    prefs = simplex_grid(2, 0.125)  # 9 preferences x 3 episodes
    key = jax.random.PRNGKey(11)
    before, to_gain = per_batch_loop(policy, prefs, 3, key, batch_size=8, first_index=2)
    assert before.sum() > 0, "a random policy should collect something in 27 episodes"
    # 6 batches of 5 in one call; with progress, the same batches one call each
    for progress in (False, True):
        results = evaluate(policy, prefs, 3, key, batch_size=5, progress=progress, first_index=2)
        np.testing.assert_array_equal(results.objective_rewards, before)
        np.testing.assert_array_equal(results.rewards_to_last_gain, to_gain)
        np.testing.assert_allclose(results.returns, (before * prefs[:, None]).sum(-1), rtol=1e-6)
        np.testing.assert_array_equal(results.preferences, prefs)


@pytest.mark.parametrize(
    "total, batch_size, expected",
    [(2020, 1024, (2, 1010)), (10302, 1024, (11, 937)), (10302, 2048, (6, 1717)), (5, 8, (1, 5))],
)
def test_batches_are_equal_and_pad_less_than_one_episode_each(total, batch_size, expected):
    batches, size = batch_layout(total, batch_size)
    assert (batches, size) == expected
    assert size <= batch_size and 0 <= batches * size - total < batches


def test_bad_batch_sizes_and_preferences_are_refused(policy):
    with pytest.raises(ValueError, match="batch_size"):
        batch_layout(10, 0)
    with pytest.raises(ValueError, match=r"\[0\.5, 0\.6.*sums to"):  # names the bad row
        evaluate(policy, [[1.0, 0.0], [0.5, 0.6]], 1, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="objectives"):
        evaluate(policy, [[0.2, 0.3, 0.5]], 1, jax.random.PRNGKey(0))
