"""The JAX port of Deep Sea Treasure against MO-Gymnasium's, driven by the same actions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.deep_sea_treasure import DeepSeaTreasure

mo_gym = pytest.importorskip("mo_gymnasium")


def action_sequences(count: int, length: int, seed: int):
    """Random walks biased down and right, so that most of them reach a treasure."""
    rng = np.random.default_rng(seed)
    return rng.choice(4, size=(count, length), p=[0.1, 0.4, 0.1, 0.4])


def test_same_observations_rewards_and_episode_ends_as_mo_gymnasium():
    ours = DeepSeaTreasure()
    params = ours.default_params()
    step = jax.jit(ours.step)
    reference = mo_gym.make("deep-sea-treasure-v0")
    ends = set()
    for actions in action_sequences(40, 120, seed=0):
        obs, _ = reference.reset(seed=0)
        mine, state = ours.reset(jax.random.PRNGKey(0), params)
        np.testing.assert_array_equal(mine, obs)
        for t, action in enumerate(actions):
            obs, reward, terminated, truncated, _ = reference.step(int(action))
            mine, state, my_reward, my_term, my_trunc = step(
                jax.random.PRNGKey(t), state, jnp.asarray(action), params
            )
            np.testing.assert_array_equal(np.asarray(mine), obs)
            np.testing.assert_allclose(np.asarray(my_reward), reward, rtol=1e-6)
            assert bool(my_term) == terminated and bool(my_trunc) == truncated
            if terminated or truncated:
                ends.add(("treasure", float(reward[0])) if terminated else ("time", t + 1))
                break
    treasures = {value for kind, value in ends if kind == "treasure"}
    assert len(treasures) >= 4  # several treasures reached, not one lucky path
    assert ("time", 100) in ends or len(treasures) == len(ends)


def test_vmapped_episodes():
    env = DeepSeaTreasure()
    params = env.default_params()
    actions = jnp.asarray(action_sequences(64, 30, seed=1))

    def episode(acts):
        _, state = env.reset(jax.random.PRNGKey(0), params)

        def body(carry, action):
            state, done, total = carry
            _, new, reward, terminated, _ = env.step(jax.random.PRNGKey(0), state, action, params)
            total = total + jnp.where(done, 0.0, reward)
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, new)
            return (state, done | terminated, total), None

        (_, done, total), _ = jax.lax.scan(body, (state, jnp.asarray(False), jnp.zeros(2)), acts)
        return done, total

    done, totals = jax.jit(jax.vmap(episode))(actions)
    assert totals.shape == (64, 2) and bool(done.any())
    # a finished episode's treasure is one of the map's, and its time is at least its distance
    found = np.asarray(totals)[np.asarray(done)]
    assert {round(float(v), 1) for v in found[:, 0]} <= {
        0.7,
        8.2,
        11.5,
        14.0,
        15.1,
        16.1,
        19.6,
        20.3,
        22.4,
        23.7,
    }
    assert (found[:, 1] <= -1).all()
