"""The JAX port of Resource Gathering against MO-Gymnasium's, with the same actions and the
same random numbers (MO-Gymnasium's enemy draws are recorded and replayed into ours)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.resource_gathering import ResourceGathering

mo_gym = pytest.importorskip("mo_gymnasium")


class RecordingGenerator:
    """Stands in for the environment's ``np_random``: draws from it and remembers the draws."""

    def __init__(self, rng):
        self.rng, self.draws = rng, []

    def random(self):
        value = self.rng.random()
        self.draws.append(value)
        return value


def test_same_observations_rewards_and_episode_ends_as_mo_gymnasium():
    ours = ResourceGathering()
    params = ours.default_params()
    transition = jax.jit(ours.transition)
    reference = mo_gym.make("resource-gathering-v0")
    rng = np.random.default_rng(0)
    outcomes = set()
    for episode in range(150):
        obs, _ = reference.reset(seed=episode)
        recorder = RecordingGenerator(np.random.default_rng(episode))
        reference.unwrapped._np_random = recorder
        mine, state = ours.reset(jax.random.PRNGKey(0), params)
        np.testing.assert_array_equal(np.asarray(mine), obs)
        for _ in range(120):
            action = int(rng.choice(4, p=[0.4, 0.2, 0.2, 0.2]))  # wander up towards the resources
            drawn = len(recorder.draws)
            obs, reward, terminated, truncated, _ = reference.step(action)
            draw = recorder.draws[-1] if len(recorder.draws) > drawn else 1.0
            mine, state, my_reward, my_term, my_trunc = transition(
                state, jnp.asarray(action), jnp.asarray(draw, jnp.float32), params
            )
            np.testing.assert_array_equal(np.asarray(mine), obs)
            np.testing.assert_array_equal(np.asarray(my_reward), reward)
            assert bool(my_term) == terminated and bool(my_trunc) == truncated
            if terminated or truncated:
                outcomes.add(tuple(float(v) for v in reward) if terminated else "time")
                break
    # killed, home empty-handed, home with gold, and home with the gem were all exercised
    assert {(-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)} <= outcomes
    assert any(o != "time" and o[2] == 1.0 for o in outcomes)


def test_step_draws_kills_at_the_set_probability():
    env = ResourceGathering()
    params = env.default_params()
    _, state = env.reset(jax.random.PRNGKey(0), params)
    # put the agent below the enemy at (1, 2) and move up into it, many times in parallel
    state = state.replace(position=jnp.asarray([2, 2], jnp.int32))
    keys = jax.random.split(jax.random.PRNGKey(1), 20000)
    step = jax.vmap(env.step, in_axes=(0, None, None, None))
    _, _, reward, terminated, _ = step(keys, state, jnp.asarray(0), params)
    assert abs(float(terminated.mean()) - 0.1) < 0.01
    np.testing.assert_array_equal(
        np.asarray(reward[terminated]), [[-1.0, 0.0, 0.0]] * int(terminated.sum())
    )
