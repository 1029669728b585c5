"""The NumPy dynamics (``gathering.numpy_env``: the batched twin and the single-env stepper of
the Gymnasium face) equal the JAX environment's, step for step, on random layouts with walls,
with and without the time-to-go plane."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gpbppo
from gpbppo.envs.gathering import EnvState, GatheringSpec
from gpbppo.envs.gathering.numpy_env import GatheringStepper, NumpyGathering


def random_spec(rng: np.random.Generator, observe_time: bool) -> GatheringSpec:
    """A random valid variant: size, objectives, items, horizon and interior walls."""
    while True:
        height, width = (int(v) for v in rng.integers(3, 10, 2))
        k = int(rng.integers(1, 5))
        n = int(rng.integers(1, 4))
        walls = rng.random((height, width)) < rng.uniform(0.0, 0.35)
        if (~walls).sum() >= 1 + k * n + 2:  # room left to move
            break
    rows = tuple("".join("#" if w else "." for w in row) for row in walls)
    return GatheringSpec(
        height, width, k, n, int(rng.integers(3, 30)), walls=rows, observe_time=observe_time
    )


def random_states(rng, walls, num_objectives, max_steps, n):
    """``n`` states: the agent on a free cell, items of random kinds on about half the others,
    times anywhere in the episode (every tenth on the last step)."""
    h, w = walls.shape
    free = ~walls.reshape(-1)
    scores = np.where(free, rng.random((n, h * w)), -1.0)
    order = np.argsort(-scores, axis=1)
    items = np.zeros((n, h * w), np.int32)
    count = max(1, int(free.sum() * 0.5))
    items[np.arange(n)[:, None], order[:, 1 : 1 + count]] = rng.integers(
        1, num_objectives + 1, (n, count)
    )
    items[rng.random((n, h * w)) < 0.3] = 0
    items[:, ~free] = 0
    pos = np.stack([order[:, 0] // w, order[:, 0] % w], 1).astype(np.int32)
    time = rng.integers(0, max_steps, n).astype(np.int32)
    time[::10] = max_steps - 1
    return pos, items.reshape(n, h, w), time


LAYOUTS = [(seed, observe_time) for seed in range(6) for observe_time in (False, True)]


@pytest.mark.parametrize("seed, observe_time", LAYOUTS)
def test_every_action_from_random_states_matches_the_jax_env(seed, observe_time):
    rng = np.random.default_rng(seed)
    spec = random_spec(rng, observe_time)
    env, params = gpbppo.make(spec)
    walls = np.asarray(params.walls)
    num_states = 40
    pos, items, time = random_states(rng, walls, spec.num_objectives, spec.max_steps, num_states)
    pos, items, time = (np.repeat(x, 8, axis=0) for x in (pos, items, time))
    actions = np.tile(np.arange(8), num_states)
    state = EnvState(agent_pos=jnp.asarray(pos), items=jnp.asarray(items), time=jnp.asarray(time))
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))
    j_obs, j_state, j_reward, j_term, j_trunc = step(
        jax.random.PRNGKey(0), state, jnp.asarray(actions), params
    )
    j_obs, j_reward, j_term, j_trunc = (np.asarray(x) for x in (j_obs, j_reward, j_term, j_trunc))
    j_start = np.asarray(jax.vmap(env.observe, in_axes=(0, None))(state, params))

    batched = NumpyGathering(spec, len(actions))
    np.testing.assert_array_equal(batched.set_state(pos, items, time), j_start)
    obs, reward, terminated, truncated = batched.step_no_reset(actions)
    np.testing.assert_array_equal(obs, j_obs)
    np.testing.assert_array_equal(reward, j_reward)
    np.testing.assert_array_equal(terminated, j_term)
    np.testing.assert_array_equal(truncated, j_trunc)
    np.testing.assert_array_equal(batched.get_state()["items"], np.asarray(j_state.items))

    one = GatheringStepper(spec)
    for i, action in enumerate(actions):
        np.testing.assert_array_equal(one.set_state(pos[i], items[i], time[i]), j_start[i])
        obs, reward, terminated, truncated = one.step(int(action))
        np.testing.assert_array_equal(obs, j_obs[i])
        np.testing.assert_array_equal(reward, j_reward[i])
        assert (terminated, truncated) == (bool(j_term[i]), bool(j_trunc[i]))
        got = one.get_state()
        np.testing.assert_array_equal(got["agent_pos"], np.asarray(j_state.agent_pos[i]))
        np.testing.assert_array_equal(got["items"], np.asarray(j_state.items[i]))
        assert got["time"] == int(j_state.time[i])
    assert obs.dtype == np.float32 and reward.dtype == np.float32
    assert obs.shape == env.observation_shape
    # the sample exercised moves, blocked moves and collections
    moved = (np.asarray(j_state.agent_pos) != pos).any(1)
    assert 0.05 < moved.mean() < 0.95 and j_reward.sum() > 0
    assert (j_term | j_trunc).any() and not (j_term | j_trunc).all()
    assert j_term.any() == observe_time


@pytest.mark.parametrize("observe_time", [False, True])
def test_whole_episodes_from_reset_match_the_jax_env(observe_time):
    """From the stepper's own resets, every step of several episodes on a walled layout."""
    spec = random_spec(np.random.default_rng(11), observe_time)
    env, params = gpbppo.make(spec)
    step = jax.jit(env.step)
    one = GatheringStepper(spec)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs = one.reset(rng).copy()
        s = one.get_state()
        state = EnvState(*(jnp.asarray(s[k]) for k in ("agent_pos", "items", "time")))
        np.testing.assert_array_equal(obs, np.asarray(env.observe(state, params)))
        for t in range(spec.max_steps):
            action = int(rng.integers(8))
            obs, reward, terminated, truncated = one.step(action)
            j_obs, state, j_reward, j_term, j_trunc = step(
                jax.random.PRNGKey(0), state, action, params
            )
            np.testing.assert_array_equal(obs, np.asarray(j_obs))
            np.testing.assert_array_equal(reward, np.asarray(j_reward))
            assert (terminated, truncated) == (bool(j_term), bool(j_trunc))
            assert terminated or truncated or t < spec.max_steps - 1
        assert (terminated, truncated) == ((True, False) if observe_time else (False, True))


def test_stepper_resets_place_everything_on_distinct_free_cells():
    spec = GatheringSpec(5, 6, 3, 2, 10, walls=("#.....", "#.##..", "......", "..#...", "......"))
    one = GatheringStepper(spec)
    walls = one.walls
    rng = np.random.default_rng(0)
    agent_hits = np.zeros(walls.shape, int)
    for _ in range(600):
        obs = one.reset(rng)
        s = one.get_state()
        r, c = s["agent_pos"]
        agent_hits[r, c] += 1
        assert not walls[r, c] and s["items"][r, c] == 0 and s["time"] == 0
        for k in (1, 2, 3):
            assert (s["items"] == k).sum() == 2
        assert not (s["items"][walls] > 0).any()
        np.testing.assert_array_equal(obs[..., 0], ~walls)
        assert obs[..., 1].sum() == 1 and obs[r, c, 1] == 1
        for k in range(3):
            np.testing.assert_array_equal(obs[..., 2 + k], s["items"] == k + 1)
    assert (agent_hits[~walls] > 0).all()  # uniform over the free cells
    assert agent_hits[~walls].max() < 3 * 600 / (~walls).sum()


def test_time_plane_counts_down_to_the_terminal_horizon():
    one = GatheringStepper("gather-2obj", observe_time=True, max_steps=4)
    obs = one.reset(np.random.default_rng(0))
    assert obs.shape == (8, 8, 5)
    np.testing.assert_array_equal(obs[..., -1], 1.0)
    for t in range(1, 5):
        obs, _, terminated, truncated = one.step(0)
        np.testing.assert_allclose(obs[..., -1], (4 - t) / 4)
        assert terminated == (t == 4) and not truncated


def test_overrides_and_errors():
    assert NumpyGathering("gather-3obj-v0", 2, max_steps=7).max_steps == 7
    with pytest.raises(ValueError, match="unknown GatheringSpec field.*region_preferences"):
        GatheringStepper("gather-2obj", region_preferences=((1.0, 0.0), (0.0, 1.0)))
    with pytest.raises(ValueError, match="walls line 2"):
        GatheringStepper("gather-2obj", walls=("." * 8, "." * 7) + ("." * 8,) * 6)
    with pytest.raises(ValueError, match="not a gathering variant.*did you mean 'gather-2obj'"):
        GatheringStepper("gather-2ob")
