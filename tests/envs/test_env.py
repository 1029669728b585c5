"""Deterministic tests of the gathering dynamics on hand-drawn layouts (docs/spec.md §1)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import agent_of, scene

import gpbppo
from gpbppo.envs.gathering.render import render_rgb, render_text

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
C_UP, C_DOWN, C_LEFT, C_RIGHT = 4, 5, 6, 7

OPEN = """
.....
.....
..A..
.....
.....
"""


@pytest.mark.parametrize(
    "action, expected", [(UP, (1, 2)), (DOWN, (3, 2)), (LEFT, (2, 1)), (RIGHT, (2, 3))]
)
def test_moves_in_each_direction(key, action, expected):
    env, params, state = scene(OPEN)
    _, state, reward, terminated, truncated = env.step(key, state, action, params)
    assert agent_of(state) == expected
    assert np.all(np.asarray(reward) == 0)
    assert not bool(terminated) and not bool(truncated)


@pytest.mark.parametrize(
    "layout, action",
    [
        ("A..\n...\n...", UP),  # border above
        ("A..\n...\n...", LEFT),  # border left
        ("...\n...\n..A", DOWN),  # border below
        ("...\n...\n..A", RIGHT),  # border right
        ("...\n.#.\n.A.", UP),  # wall
        ("...\nA#.\n...", RIGHT),  # wall
        ("...\n.1.\n.A.", UP),  # item of objective 1 blocks
        ("...\n.A2\n...", RIGHT),  # item of objective 2 blocks
    ],
)
def test_blocked_moves_leave_agent_in_place(key, layout, action):
    env, params, state = scene(layout)
    _, new_state, reward, _, _ = env.step(key, state, action, params)
    assert agent_of(new_state) == agent_of(state)
    np.testing.assert_array_equal(np.asarray(new_state.items), np.asarray(state.items))
    assert np.all(np.asarray(reward) == 0)


@pytest.mark.parametrize(
    "layout, action, expected_pos, expected_reward",
    [
        ("...\n.1.\n.A.", C_UP, (1, 1), [1, 0]),
        (".A.\n.2.\n...", C_DOWN, (1, 1), [0, 1]),
        ("...\n1A.\n...", C_LEFT, (1, 0), [1, 0]),
        ("...\n.A2\n...", C_RIGHT, (1, 2), [0, 1]),
    ],
)
def test_collect_steps_into_the_item_cell(key, layout, action, expected_pos, expected_reward):
    env, params, state = scene(layout)
    _, new_state, reward, _, _ = env.step(key, state, action, params)
    assert agent_of(new_state) == expected_pos
    assert int(new_state.items[expected_pos]) == 0
    assert int(np.asarray(new_state.items).sum()) == 0
    np.testing.assert_array_equal(np.asarray(reward), expected_reward)


def test_collect_three_objectives_reward_is_unit_vector(key):
    env, params, state = scene("...\n.A3\n...", num_objectives=3)
    _, _, reward, _, _ = env.step(key, state, C_RIGHT, params)
    np.testing.assert_array_equal(np.asarray(reward), [0, 0, 1])


@pytest.mark.parametrize(
    "layout, action",
    [
        ("...\n.A.\n...", C_UP),  # nothing there
        ("A..\n...\n...", C_UP),  # border
        ("...\n.A#\n...", C_RIGHT),  # wall
        ("...\n.A.\n.1.", C_UP),  # item in another direction
    ],
)
def test_collect_without_item_does_nothing(key, layout, action):
    env, params, state = scene(layout)
    _, new_state, reward, _, _ = env.step(key, state, action, params)
    assert agent_of(new_state) == agent_of(state)
    np.testing.assert_array_equal(np.asarray(new_state.items), np.asarray(state.items))
    assert np.all(np.asarray(reward) == 0)


def test_truncation_at_horizon_not_termination(key):
    env, params, state = scene(OPEN, max_steps=3)
    flags = []
    for _ in range(3):
        _, state, _, terminated, truncated = env.step(key, state, UP, params)
        flags.append((bool(terminated), bool(truncated)))
    assert flags == [(False, False), (False, False), (False, True)]


def test_autoreset_returns_final_observation_and_fresh_state(key):
    env, params, state = scene("....\n.A1.\n....\n....", max_steps=1, items_per_objective=1)
    obs, new_state, reward, _, truncated, final_obs = env.step_autoreset(
        key, state, C_RIGHT, params
    )
    assert bool(truncated)
    np.testing.assert_array_equal(np.asarray(reward), [1, 0])
    # the final observation shows the agent on the collected item's cell
    assert float(final_obs[1, 2, 1]) == 1.0 and float(final_obs[..., 2].sum()) == 0
    # the next episode starts fresh: time 0, all 2 items placed again
    assert int(new_state.time) == 0
    assert int((np.asarray(new_state.items) > 0).sum()) == 2
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(env.observe(new_state, params)))


def test_reset_places_everything_on_distinct_free_cells():
    env, params = gpbppo.make("gather-2obj")
    keys = jax.random.split(jax.random.PRNGKey(1), 256)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    items = np.asarray(states.items)
    agents = np.asarray(states.agent_pos)
    for k in (1, 2):
        assert np.all((items == k).sum((1, 2)) == 6)
    # the agent never shares its cell with an item
    assert np.all(items[np.arange(256), agents[:, 0], agents[:, 1]] == 0)
    # placements differ between keys and cover the whole grid
    assert len({a.tobytes() for a in items}) == 256
    assert (items > 0).any(0).all()


def test_reset_respects_walls():
    walls = ("#" * 6,) + ("#....#",) * 4 + ("#" * 6,)
    env, params = gpbppo.make(
        "gather-2obj", height=6, width=6, walls=walls, region_map=None, items_per_objective=4
    )
    keys = jax.random.split(jax.random.PRNGKey(2), 64)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    wall_mask = np.asarray(params.walls)
    items = np.asarray(states.items)
    assert np.all(items[:, wall_mask] == 0)
    agents = np.asarray(states.agent_pos)
    assert not wall_mask[agents[:, 0], agents[:, 1]].any()
    # 16 free cells, 1 agent + 8 items
    assert np.all((items > 0).sum((1, 2)) == 8)


def test_observation_layers(key):
    env, params, state = scene("#..\n.A1\n2..", num_objectives=2)
    obs = np.asarray(env.observe(state, params))
    assert obs.shape == (3, 3, 4) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[..., 0], [[0, 1, 1], [1, 1, 1], [1, 1, 1]])
    np.testing.assert_array_equal(obs[..., 1], [[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(obs[..., 2], [[0, 0, 0], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(obs[..., 3], [[0, 0, 0], [0, 0, 0], [1, 0, 0]])


def test_preference_planes_are_appended_by_augment(key):
    from gpbppo.networks import augment

    env, params, state = scene("#..\n.A1\n2..")
    obs = env.observe(state, params)
    aug = np.asarray(augment(obs[None], jnp.array([[0.7, 0.3]])))[0]
    assert aug.shape == (3, 3, 6)
    np.testing.assert_allclose(aug[..., 4], 0.7)
    np.testing.assert_allclose(aug[..., 5], 0.3)
    np.testing.assert_array_equal(aug[..., :4], np.asarray(obs))


@pytest.mark.parametrize("env_id", gpbppo.registered_ids())
def test_jit_vmap_smoke_every_registered_env(env_id):
    env, params = gpbppo.make(env_id)
    n = 32
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step_autoreset, in_axes=(0, 0, 0, None)))
    obs, state = reset(keys, params)
    assert obs.shape == (n, *env.observation_shape)
    total = jnp.zeros((n, env.num_objectives))
    horizon = int(params.max_steps)
    for t in range(horizon):
        actions = jax.random.randint(jax.random.PRNGKey(t), (n,), 0, env.num_actions)
        obs, state, reward, terminated, truncated, _ = step(keys, state, actions, params)
        total = total + reward
        assert bool(truncated.all()) == (t == horizon - 1)
        assert not bool(terminated.any())
    assert obs.shape == (n, *env.observation_shape)
    assert float(total.sum()) > 0  # random play collects something


def test_make_aliases_and_errors():
    env_a, _ = gpbppo.make("gather-3obj")
    env_b, _ = gpbppo.make("gather-3obj-v0")
    assert env_a == env_b and env_a.num_objectives == 3 and env_a.height == 10
    with pytest.raises(ValueError, match="unknown environment id 'gather-2ob'.*did you mean"):
        gpbppo.make("gather-2ob")
    with pytest.raises(ValueError, match="free cells"):
        gpbppo.make("gather-2obj", height=3, width=3, region_map=None)


def test_renderers(key):
    env, params, state = scene("#..\n.A1\n2..")
    assert render_text(state, params) == "# . .\n. A 1\n2 . ."
    image = render_rgb(state, params, cell=8)
    assert image.shape == (24, 24, 3) and image.dtype == np.uint8
    assert not np.array_equal(image[8:16, 8:16], image[16:24, 8:16])


@pytest.mark.parametrize(
    "overrides, message",
    [
        (dict(height=3, width=3, region_map=None), "grid has 9 free cells but needs 13"),
        (dict(walls=("#" * 8,) * 8, region_map=None), "grid has 0 free cells"),
        (
            dict(walls=("." * 7,) * 8, region_map=None),
            "walls line 1 .* 7 characters, expected width 8",
        ),
        (dict(walls=("." * 8,) * 7, region_map=None), "walls has 7 lines, expected height 8"),
        (
            dict(walls=("." * 8,) * 2 + ("..x.....",) + ("." * 8,) * 5),
            "walls line 3 .* column 3: 'x'",
        ),
        (dict(region_map=("0000",) * 8), "region_map line 1 .* 4 characters, expected width 8"),
        (dict(region_map=("00002222",) * 8), r"never region\(s\) \[1\]"),
        # what the regions favour is the region shift's data (tests/evaluation/test_scenarios.py)
        (dict(region_preferences=((1.0, 0.0), (0.0, 1.0))), "scenario data.*region_shift"),
        (dict(max_steps=0), "max_steps must be a positive integer"),
        (dict(num_objectives=10), "at most 9"),
    ],
)
def test_environment_parameters_are_validated(overrides, message):
    with pytest.raises(ValueError, match=message):
        gpbppo.make("gather-2obj", **overrides)


def test_layout_parsing_errors():
    from gpbppo.envs.gathering.layouts import parse_layout, parse_regions

    with pytest.raises(ValueError, match="different lengths"):
        parse_layout("...\n..")
    with pytest.raises(ValueError, match="more than one agent"):
        parse_layout("A.A")
    with pytest.raises(ValueError, match="unknown layout character 'x'"):
        parse_layout("A.x")
    with pytest.raises(ValueError, match="digits only"):
        parse_regions("01\n0a")


@pytest.mark.parametrize("times", ["all-running", "some-ending", "all-ending"])
def test_step_autoreset_batch_equals_vmapped_step_autoreset(times):
    """The batched auto-reset (resets only when some env ended) changes no result."""
    env, params = gpbppo.make("gather-2obj")
    n = 6
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    last = int(params.max_steps) - 1
    time = {
        "all-running": [0] * n,
        "some-ending": [0, last, 3, last, 7, 1],
        "all-ending": [last] * n,
    }
    states = states.replace(time=jnp.asarray(time[times], jnp.int32))
    actions = jnp.arange(n, dtype=jnp.int32) % env.num_actions
    step_keys = jax.random.split(jax.random.PRNGKey(1), n)
    expected = jax.vmap(env.step_autoreset, in_axes=(0, 0, 0, None))(
        step_keys, states, actions, params
    )
    got = jax.jit(env.step_autoreset_batch)(step_keys, states, actions, params)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(expected), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert bool(got[4].any()) == (times != "all-running")  # truncated


def test_top_indices_equals_top_k():
    from gpbppo.envs.gathering.env import top_indices

    scores = jax.random.uniform(jax.random.PRNGKey(0), (50, 64))
    ours = jax.vmap(lambda s: top_indices(s, 13))(scores)
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(jax.lax.top_k(scores, 13)[1]))
