"""Property tests of the dynamics over random layouts and action sequences (hypothesis)."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpbppo.envs.gathering import EnvParams, GatheringEnv

reset = jax.jit(GatheringEnv.reset, static_argnums=0)
step = jax.jit(GatheringEnv.step, static_argnums=0)


@st.composite
def worlds(draw):
    height = draw(st.integers(2, 6))
    width = draw(st.integers(2, 6))
    k = draw(st.integers(1, 3))
    cells = height * width
    n = draw(st.integers(1, max(1, (cells - 1) // (2 * k))))
    walls = np.array(draw(st.lists(st.booleans(), min_size=cells, max_size=cells)))
    # keep enough free cells for the agent and every item
    free_needed = 1 + k * n
    for i in np.flatnonzero(walls)[: max(0, free_needed - int((~walls).sum()))]:
        walls[i] = False
    walls = walls.reshape(height, width)
    actions = draw(st.lists(st.integers(0, 7), min_size=1, max_size=30))
    seed = draw(st.integers(0, 2**31 - 1))
    return GatheringEnv(height, width, k, n), walls, actions, seed


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_invariants_hold_along_random_trajectories(world):
    env, walls, actions, seed = world
    params = EnvParams(
        walls=jnp.asarray(walls),
        max_steps=jnp.asarray(1000, jnp.int32),
        region_map=jnp.zeros(walls.shape, jnp.int32),
    )
    obs, state = reset(env, jax.random.PRNGKey(seed), params)
    kinds = np.arange(1, env.num_objectives + 1)
    counts = (np.asarray(state.items)[..., None] == kinds).sum((0, 1))
    assert (counts == env.items_per_objective).all()
    collected = np.zeros(env.num_objectives)
    for action in actions:
        before = np.asarray(state.items)
        obs, state, reward, terminated, truncated = step(
            env, jax.random.PRNGKey(0), state, jnp.asarray(action), params
        )
        items = np.asarray(state.items)
        reward = np.asarray(reward)
        r, c = (int(v) for v in np.asarray(state.agent_pos))
        # items are never created, moved or duplicated: only the reward's item disappears
        assert reward.sum() in (0.0, 1.0) and set(np.unique(reward)) <= {0.0, 1.0}
        removed = (before[..., None] == kinds).sum((0, 1)) - (items[..., None] == kinds).sum((0, 1))
        np.testing.assert_array_equal(removed, reward)
        assert ((before != items) <= (items == 0)).all()
        collected += reward
        # the agent is never on a wall or an item
        assert not walls[r, c] and items[r, c] == 0
        # the observation agrees with the state
        o = np.asarray(obs)
        np.testing.assert_array_equal(o[..., 0], ~walls)
        assert o[..., 1].sum() == 1 and o[r, c, 1] == 1
        np.testing.assert_array_equal(o[..., 2:], (items[..., None] == kinds).astype(np.float32))
        assert not bool(terminated)
    final = (np.asarray(state.items)[..., None] == kinds).sum((0, 1))
    np.testing.assert_array_equal(final + collected, env.items_per_objective)
