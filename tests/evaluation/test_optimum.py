"""The exact optimum per episode (docs/spec.md §5): equal to an exhaustive search over action sequences
stepped by the real environment on tiny layouts; its plans replay to it in the environment;
no policy beats it; and it is computed on the very episodes the evaluation plays."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_NET

import gpbppo
from gpbppo.envs.gathering import EnvParams, EnvState, GatheringEnv, parse_layout
from gpbppo.evaluation.optimum import (
    cell_distances,
    evaluation_episode_keys,
    evaluation_reset_keys,
    optimal_plans,
    optimal_returns,
    optimum_of_episodes,
    preference_weights,
    region_weights,
    reset_states,
    scenario_reset_keys,
)
from gpbppo.evaluation.rollout import evaluate
from gpbppo.evaluation.scenarios import region_shift_episodes, time_shift_rewards
from gpbppo.networks import init_params, layer_names
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO

DOWN, RIGHT, C_UP, C_DOWN, C_RIGHT = 1, 3, 4, 5, 7  # the environment's actions


# ------------------------------------------------------------------------------ helpers
def tiny_env(walls: np.ndarray, num_objectives: int, regions: np.ndarray | None = None):
    env = GatheringEnv(walls.shape[0], walls.shape[1], num_objectives, 1)
    params = EnvParams(
        walls=jnp.asarray(walls),
        max_steps=jnp.asarray(1000, jnp.int32),  # the searches below count steps themselves
        region_map=jnp.asarray(np.zeros(walls.shape) if regions is None else regions, jnp.int32),
    )
    return env, params


@partial(jax.jit, static_argnums=0)
def step_batch(env, agent_pos, items, actions, params):
    """The real ``env.step`` over a batch: new positions, items and reward vectors."""
    states = EnvState(agent_pos=agent_pos, items=items, time=jnp.zeros(items.shape[0], jnp.int32))
    keys = jax.random.split(jax.random.PRNGKey(0), items.shape[0])
    _, new, reward, _, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
        keys, states, actions, params
    )
    return new.agent_pos, new.items, reward


def gain(reward, new_pos, params, score):
    """What steps score, ``(N,)`` from rewards ``(N, K)``: ``w . r`` with ``score =
    {"preferences": w}``; with ``{"region_preferences": (R, K)}`` the preference of the region
    of the cell the agent stepped into, as the region shift scores it."""
    if "preferences" in score:
        return reward @ np.asarray(score["preferences"], np.float64)
    region = np.asarray(params.region_map)[new_pos[:, 0], new_pos[:, 1]]
    return (np.asarray(score["region_preferences"], np.float64)[region] * reward).sum(-1)


def brute_force(env, params, agent, items, horizon, score, gamma=1.0) -> float:
    """The best return over all ``8^T`` action sequences, stepped by the real environment
    (with ``gamma``, of the discounted return ``sum_{t < T} gamma^t w . r_t``).

    A forward search over the distinct states reached after each step, keeping the best
    return so far for each: a state's future does not depend on how it was reached (all of a
    frontier's states are at the same step), so this is the maximum over every sequence,
    without enumerating them one by one.
    """
    num_items = int((items > 0).sum())
    capacity = env.height * env.width * 2**num_items * 8  # every (cell, item subset, action)
    frontier = {(int(agent[0]), int(agent[1]), items.astype(np.int32).tobytes()): 0.0}
    for t in range(horizon):
        keys = list(frontier)
        pos = np.repeat(np.array([k[:2] for k in keys], np.int32), 8, axis=0)
        grid = np.stack([np.frombuffer(k[2], np.int32).reshape(items.shape) for k in keys])
        grid = np.repeat(grid, 8, axis=0)
        actions = np.tile(np.arange(8, dtype=np.int32), len(keys))
        count = len(actions)
        pad = capacity - count
        new_pos, new_items, reward = step_batch(
            env,
            jnp.asarray(np.pad(pos, ((0, pad), (0, 0)))),
            jnp.asarray(np.pad(grid, ((0, pad), (0, 0), (0, 0)))),
            jnp.asarray(np.pad(actions, (0, pad))),
            params,
        )
        new_pos, new_items = np.asarray(new_pos)[:count], np.asarray(new_items)[:count]
        scores = gain(np.asarray(reward, np.float64)[:count], new_pos, params, score)
        before = np.repeat([frontier[k] for k in keys], 8)
        following: dict = {}
        for p, g, total in zip(new_pos, new_items, before + gamma**t * scores, strict=True):
            key = (int(p[0]), int(p[1]), g.tobytes())
            following[key] = max(following.get(key, -1.0), float(total))
        frontier = following
    return max(frontier.values())


def replay(env, params, agent, items, actions, score):
    """Return and summed reward vector ``(K,)`` of ``actions`` (``-1``: the plan has ended)
    stepped by the real environment from the layout."""
    total, counts = 0.0, np.zeros(env.num_objectives)
    pos, grid = np.asarray(agent, np.int32)[None], np.asarray(items, np.int32)[None]
    for action in actions:
        if action < 0:
            break
        pos, grid, reward = step_batch(
            env, jnp.asarray(pos), jnp.asarray(grid), jnp.asarray([action], jnp.int32), params
        )
        pos, grid, reward = np.asarray(pos), np.asarray(grid), np.asarray(reward, np.float64)
        total += float(gain(reward, pos, params, score)[0])
        counts += reward[0]
    return total, counts


def random_layout(rng, height, width, kinds, wall_fraction):
    """Walls, agent (row, col) and items ``(H, W)`` (``kinds``: the objective of each item,
    0-based) placed on distinct free cells."""
    while True:
        walls = rng.random((height, width)) < wall_fraction
        free = np.flatnonzero(~walls.reshape(-1))
        if len(free) >= 1 + len(kinds):
            break
    cells = rng.choice(free, 1 + len(kinds), replace=False)
    items = np.zeros(height * width, np.int32)
    items[cells[1:]] = np.asarray(kinds) + 1
    return walls, divmod(int(cells[0]), width), items.reshape(height, width)


def random_preference(rng, k):
    w = rng.dirichlet(np.ones(k))
    if rng.random() < 0.4:  # the zero-weight corner: some objective not wanted at all
        w[rng.integers(k)] = 0.0
        w = w / w.sum()
    return w


def tiny_case(rng, shapes, kinds, wall_fraction):
    """A random tiny layout with its environment (two column regions): ``(env, params,
    agent, items, K)``."""
    height, width = shapes
    k = max(kinds) + 1
    walls, agent, items = random_layout(rng, height, width, kinds, wall_fraction)
    regions = (np.arange(width) * 2 // width)[None].repeat(height, 0)
    env, params = tiny_env(walls, k, regions)
    return env, params, agent, items, k


def tiny_score(rng, k, by_region: bool) -> dict:
    """A random scoring: one preference, or one per region (``by_region``)."""
    if by_region:
        return {"region_preferences": [random_preference(rng, k) for _ in range(2)]}
    return {"preferences": random_preference(rng, k)}


def solve(env, params, agent, items, horizon, score):
    states = EnvState(
        agent_pos=np.asarray(agent, np.int32)[None],
        items=np.asarray(items)[None],
        time=np.zeros(1, np.int32),
    )
    return optimum_of_episodes(env, params, states, horizon=horizon, **score)


# ------------------------------------------------------------------ distances and weights
def test_cell_distances_go_around_walls():
    walls, _, _ = parse_layout(
        """
        ..#.
        ..#.
        ....
        ###.
        #.#.
        """
    )
    dist = cell_distances(walls).reshape(5, 4, 5, 4)
    assert dist[0, 0, 0, 0] == 0
    assert dist[0, 0, 0, 3] == 7  # down to row 2, across, back up: Manhattan would say 3
    assert dist[0, 0, 4, 3] == 7
    assert dist[0, 0, 4, 1] == -1  # walled in
    assert dist[0, 0, 0, 2] == -1  # a wall
    np.testing.assert_array_equal(cell_distances(walls), cell_distances(walls).T)


def test_weights_follow_objectives_and_regions():
    items = np.array([[1, 0, 2], [2, 0, 1]])
    np.testing.assert_allclose(
        preference_weights(items, [0.7, 0.3]), [[0.7, 0, 0.3], [0.3, 0, 0.7]]
    )
    regions = np.array([[0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose(
        region_weights(items, regions, [[1.0, 0.0], [0.2, 0.8]]), [[1, 0, 0.8], [0, 0, 0.2]]
    )


# ------------------------------------------------------------------- against brute force
def test_a_blocking_item_of_no_value_is_collected_to_pass():
    walls, agent, items = parse_layout(
        """
        A2.1
        ####
        """
    )
    env, params = tiny_env(walls, 2)
    score = {"preferences": [1.0, 0.0]}
    for horizon, expected in [(2, 0.0), (3, 1.0), (8, 1.0)]:
        plans = solve(env, params, agent, items, horizon, score)
        assert plans.returns[0] == expected
        assert brute_force(env, params, agent, items, horizon, score) == expected
    np.testing.assert_array_equal(plans.objective_counts[0], [1, 1])  # the blocker went too
    np.testing.assert_array_equal(plans.actions[0, :3], [C_RIGHT, RIGHT, C_RIGHT])


def test_the_walk_goes_around_an_item_of_no_value_where_a_shortest_path_does():
    walls, agent, items = parse_layout(
        """
        A.
        2.
        .1
        """
    )
    env, params = tiny_env(walls, 2)
    plans = solve(env, params, agent, items, 3, {"preferences": [1.0, 0.0]})
    assert plans.returns[0] == 1.0
    # down first would enter the 2 (worth nothing here) on a path of the same length
    np.testing.assert_array_equal(plans.actions[0, :3], [RIGHT, DOWN, C_DOWN])
    np.testing.assert_array_equal(plans.objective_counts[0], [1, 0])
    total, counts = replay(env, params, agent, items, plans.actions[0], {"preferences": [1, 0]})
    assert total == 1.0 and list(counts) == [1, 0]
    # where the 2 is worth something it is just another cell of a shortest path
    plans = solve(env, params, agent, items, 3, {"preferences": [0.5, 0.5]})
    assert plans.returns[0] == 1.0


def test_walled_off_items_are_out_of_reach():
    walls, agent, items = parse_layout(
        """
        A..#1
        .2.##
        ...#.
        """
    )
    env, params = tiny_env(walls, 2)
    plans = solve(env, params, agent, items, 20, {"preferences": [0.9, 0.1]})
    assert plans.returns[0] == pytest.approx(0.1)


@pytest.mark.parametrize("seed", range(16))
def test_matches_exhaustive_search_on_tiny_layouts(seed):
    rng = np.random.default_rng(seed)
    shapes = [(4, 4), (3, 5), (4, 5)][seed % 3]
    kinds = [0, 0, 1, 1] if seed % 2 else [0, 1, 2, 1]
    env, params, agent, items, k = tiny_case(rng, shapes, kinds, wall_fraction=0.25)
    score = tiny_score(rng, k, by_region=seed % 4 == 3)
    for horizon in sorted({0, 1, int(rng.integers(2, 7)), 8}):
        plans = solve(env, params, agent, items, horizon, score)
        expected = brute_force(env, params, agent, items, horizon, score)
        assert plans.returns[0] == pytest.approx(expected, abs=1e-9), (horizon, score)
        total, counts = replay(env, params, agent, items, plans.actions[0], score)
        assert total == pytest.approx(expected, abs=1e-9)
        np.testing.assert_array_equal(counts, plans.objective_counts[0])
        assert plans.num_steps[0] <= horizon


def discounted_value_iteration(env, params, agent, items, gamma, score) -> float:
    """The best infinite-horizon discounted return ``sum_t gamma^t w . r_t`` from the layout,
    by value iteration over every (cell, items left) state, each action stepped by the real
    environment: the thesis' objective, solved without the programme's model of it."""
    cells = [(r, c) for r in range(env.height) for c in range(env.width)]
    item_cells = list(zip(*np.nonzero(items), strict=True))
    subsets = range(1 << len(item_cells))

    def grid_of(subset):
        grid = np.zeros_like(items)
        for bit, (r, c) in enumerate(item_cells):
            if subset >> bit & 1:
                grid[r, c] = items[r, c]
        return grid

    states = [(cell, subset) for cell in cells for subset in subsets]
    index = {state: i for i, state in enumerate(states)}
    pos = np.repeat(np.array([cell for cell, _ in states], np.int32), 8, axis=0)
    grid = np.repeat(np.stack([grid_of(subset) for _, subset in states]), 8, axis=0)
    actions = np.tile(np.arange(8, dtype=np.int32), len(states))
    new_pos, new_items, reward = (
        np.asarray(x) for x in step_batch(env, pos, grid, actions, params)
    )
    gains = gain(np.asarray(reward, np.float64), new_pos, params, score).reshape(-1, 8)
    following = np.array(
        [
            index[
                (
                    tuple(int(v) for v in p),
                    sum(1 << b for b, (r, c) in enumerate(item_cells) if g[r, c]),
                )
            ]
            for p, g in zip(new_pos, new_items, strict=True)
        ]
    ).reshape(-1, 8)
    values = np.zeros(len(states))
    for _ in range(20_000):
        updated = (gains + gamma * values[following]).max(1)
        if np.abs(updated - values).max() < 1e-12:
            break
        values = updated
    return float(values[index[(tuple(agent), len(list(subsets)) - 1)]])


@pytest.mark.parametrize("seed", range(8))
def test_the_thesis_objective_plan_matches_value_iteration(seed):
    """With ``gamma``, the plans are those of the infinite-horizon discounted objective
    (docs/spec.md §5.4): replayed in full they earn the value iteration's optimum of that
    objective, and their return is what the first ``T`` of their steps collect, never more
    than the optimum."""
    rng = np.random.default_rng(100 + seed)
    shapes = [(4, 4), (3, 5)][seed % 2]
    kinds = [0, 1, 1, 0] if seed % 2 else [0, 1, 2]
    env, params, agent, items, k = tiny_case(rng, shapes, kinds, wall_fraction=0.2)
    score = tiny_score(rng, k, by_region=seed % 4 == 3)
    gamma = [0.9, 0.995][seed % 2]
    full = solve(env, params, agent, items, 60, {**score, "gamma": gamma})  # every item in time
    discounted = 0.0
    pos, grid = np.asarray(agent, np.int32)[None], np.asarray(items, np.int32)[None]
    for t, action in enumerate(full.actions[0][full.actions[0] >= 0]):
        step = step_batch(env, pos, grid, np.asarray([action], np.int32), params)
        pos, grid, reward = (np.asarray(x) for x in step)
        discounted += gamma**t * float(gain(np.asarray(reward, np.float64), pos, params, score)[0])
    expected = discounted_value_iteration(env, params, agent, items, gamma, score)
    assert discounted == pytest.approx(expected, rel=1e-5, abs=1e-9)
    for horizon in (0, 3, 6):
        plans = solve(env, params, agent, items, horizon, {**score, "gamma": gamma})
        total, counts = replay(env, params, agent, items, plans.actions[0], score)
        assert plans.returns[0] == pytest.approx(total, abs=1e-9)
        np.testing.assert_array_equal(counts, plans.objective_counts[0])
        assert plans.num_steps[0] <= horizon
        assert (
            plans.returns[0] <= solve(env, params, agent, items, horizon, score).returns[0] + 1e-9
        )


def discounted_replay(env, params, agent, items, actions, score, gamma) -> float:
    """``sum_t gamma^t w . r_t`` of ``actions`` (``-1``: the plan has ended), stepped by the
    real environment."""
    total, pos, grid = 0.0, np.asarray(agent, np.int32)[None], np.asarray(items, np.int32)[None]
    for t, action in enumerate(actions[actions >= 0]):
        step = step_batch(env, pos, grid, np.asarray([action], np.int32), params)
        pos, grid, reward = (np.asarray(x) for x in step)
        total += gamma**t * float(gain(np.asarray(reward, np.float64), pos, params, score)[0])
    return total


@pytest.mark.parametrize("seed", range(8))
def test_the_finite_horizon_objective_plan_matches_exhaustive_search(seed):
    """With ``gamma`` and ``horizon_terminal``, the plans are those of the discounted return
    counted within ``T`` steps (a learner that observes time, ``observe_time``): their
    discounted return is the best over all action sequences, their return what they collect,
    never above the optimum; at ``gamma = 1`` they reach the optimum."""
    rng = np.random.default_rng(200 + seed)
    shapes = [(4, 4), (3, 5)][seed % 2]
    kinds = [0, 1, 1, 0] if seed % 2 else [0, 1, 2]
    env, params, agent, items, k = tiny_case(rng, shapes, kinds, wall_fraction=0.2)
    score = tiny_score(rng, k, by_region=seed % 4 == 3)
    gamma = [0.6, 0.9][seed % 2]  # steep discounts, where order and total disagree most
    for horizon in (0, 3, int(rng.integers(4, 8))):
        own = {**score, "gamma": gamma, "horizon_terminal": True}
        plans = solve(env, params, agent, items, horizon, own)
        expected = brute_force(env, params, agent, items, horizon, score, gamma=gamma)
        got = discounted_replay(env, params, agent, items, plans.actions[0], score, gamma)
        assert got == pytest.approx(expected, rel=1e-5, abs=1e-7), horizon
        total, counts = replay(env, params, agent, items, plans.actions[0], score)
        assert plans.returns[0] == pytest.approx(total, abs=1e-9)
        np.testing.assert_array_equal(counts, plans.objective_counts[0])
        optimum = solve(env, params, agent, items, horizon, score).returns[0]
        assert plans.returns[0] <= optimum + 1e-9
        at_one = solve(env, params, agent, items, horizon, {**own, "gamma": 1.0})
        assert at_one.returns[0] == pytest.approx(optimum, abs=1e-6)


def test_the_finite_horizon_table_is_the_same_in_chunks(monkeypatch):
    """Processing each subset layer in chunks (``FINITE_CHUNK_BYTES``, what lets gather-3obj's
    18 items over 40 steps fit in memory) gives the same table, entry for entry, as whole
    layers: here one subset per chunk against one chunk per layer."""
    from gpbppo.evaluation import orders

    rng = np.random.default_rng(7)
    n, horizon = 7, 12
    start = rng.integers(1, 5, n)
    dist = rng.integers(1, 5, (n, n))
    dist = np.minimum(dist, dist.T)
    np.fill_diagonal(dist, 0)
    values = rng.uniform(0.1, 1.0, n).astype(np.float32)
    discount = (0.9 ** (np.arange(horizon + 1) - 1.0)).astype(np.float32)
    assert orders.finite_table_bytes(18, 40) < orders.FINITE_TABLE_BUDGET  # gather-3obj fits
    orders._finite_discounted_table.cache_clear()
    whole = np.asarray(orders._finite_discounted_table(n, horizon)(start, dist, values, discount))
    monkeypatch.setattr(orders, "FINITE_CHUNK_BYTES", 1)
    orders._finite_discounted_table.cache_clear()
    chunked = orders._finite_discounted_table(n, horizon)(start, dist, values, discount)
    orders._finite_discounted_table.cache_clear()  # no one-row programme for later tests
    assert (whole > 0).sum() > 100  # reachable orders: the comparison is not of empty tables
    np.testing.assert_array_equal(whole, np.asarray(chunked))


def test_the_finite_horizon_objective_is_not_capped_on_gather_2obj():
    """The project preset's objective (time observed, horizon terminal, gamma 0.995) keeps
    its plans within 0.5% of the optimum of the same layouts at every selected preference
    (docs/spec.md §5.4), unlike the thesis' (96% at [0.7,0.3]); out-of-range settings are
    refused in one line."""
    env, params = gpbppo.make("gather-2obj")
    keys = scenario_reset_keys(jax.random.PRNGKey(4), 100)
    for w in ([1.0, 0.0], [0.9, 0.1], [0.7, 0.3], [0.5, 0.5]):
        optimum = optimum_of_episodes(env, params, keys, w).returns
        own = optimum_of_episodes(env, params, keys, w, gamma=0.995, horizon_terminal=True)
        assert (own.returns <= optimum + 1e-9).all()
        assert own.returns.mean() / optimum.mean() > 0.995
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\] for the finite"):
        optimum_of_episodes(env, params, keys, [0.5, 0.5], gamma=1.5, horizon_terminal=True)
    with pytest.raises(ValueError, match="horizon_terminal needs gamma"):
        optimum_of_episodes(env, params, keys, [0.5, 0.5], horizon_terminal=True)


def test_the_thesis_objective_caps_below_the_optimum_on_gather_2obj():
    """docs/spec.md §5.4's figures: at [0.7,0.3] the thesis' objective's plans reach about 96%
    of the optimum of the same layouts, at [1,0] above 99%; a nonsense gamma is refused."""
    env, params = gpbppo.make("gather-2obj")
    keys = scenario_reset_keys(jax.random.PRNGKey(4), 100)
    for w, low, high in [([0.7, 0.3], 0.94, 0.98), ([1.0, 0.0], 0.985, 1.0)]:
        optimum = optimum_of_episodes(env, params, keys, w).returns
        own = optimum_of_episodes(env, params, keys, w, gamma=0.995).returns
        assert (own <= optimum + 1e-9).all()
        assert low < own.mean() / optimum.mean() < high
    for gamma in (0.0, 1.0, -0.5):
        with pytest.raises(ValueError, match="gamma must be in"):
            optimum_of_episodes(env, params, keys, [0.5, 0.5], gamma=gamma)


# ------------------------------------------------------------------------ on the presets
@pytest.mark.parametrize(
    "env_id, score, horizon, episodes",
    [
        ("gather-2obj", {"preferences": [0.7, 0.3]}, None, 24),
        ("gather-2obj", {"preferences": [1.0, 0.0]}, None, 24),
        ("gather-2obj", {"region_preferences": np.eye(2)}, 30, 24),  # the region shift's
        ("gather-3obj", {"preferences": [0.25, 0.5, 0.25]}, None, 2),  # all 18 items in play
        ("gather-3obj", {"region_preferences": np.eye(3)}, 40, 8),
    ],
)
def test_plans_replay_to_the_optimum_on_the_presets(env_id, score, horizon, episodes):
    env, params = gpbppo.make(env_id)
    keys = scenario_reset_keys(jax.random.PRNGKey(3), episodes)
    plans = optimum_of_episodes(env, params, keys, horizon=horizon, **score)
    states = reset_states(env, params, keys)
    for e in range(episodes):
        total, counts = replay(
            env, params, states.agent_pos[e], states.items[e], plans.actions[e], score
        )
        assert total == pytest.approx(plans.returns[e], abs=1e-6)
        np.testing.assert_array_equal(counts, plans.objective_counts[e])
    assert plans.returns.mean() > 4.5  # the thesis' ceilings are 5.6-6.0 on these presets


def test_optimum_grows_with_the_horizon_up_to_every_item():
    env, params = gpbppo.make("gather-2obj")
    states = reset_states(env, params, scenario_reset_keys(jax.random.PRNGKey(1), 40))
    args = (np.asarray(params.walls), states.agent_pos, states.items)
    weights = preference_weights(states.items, [0.5, 0.5])
    previous = np.zeros(40)
    for horizon in [0, 3, 10, 25, 40, 200]:  # 200 takes the 16-bit table
        returns = optimal_returns(*args, weights, horizon)
        assert (returns >= previous - 1e-12).all()
        previous = returns
    assert (optimal_returns(*args, weights, 0) == 0).all()
    np.testing.assert_allclose(previous, 6.0)  # an open 8x8 grid: all 12 items in 200 steps


def test_zero_weight_items_left_out_change_nothing():
    """Leaving the zero-value items out of the programme is exact: giving them a tiny value
    (so they enter it) moves the optimum by at most that value times their number."""
    env, params = gpbppo.make("gather-2obj")
    states = reset_states(env, params, scenario_reset_keys(jax.random.PRNGKey(2), 30))
    args = (np.asarray(params.walls), states.agent_pos, states.items)
    exact = optimal_returns(*args, preference_weights(states.items, [1.0, 0.0]), 25)
    tiny = 1e-6
    nudged = optimal_returns(*args, preference_weights(states.items, [1.0, tiny]), 25)
    assert (nudged >= exact).all() and (nudged <= exact + 6 * tiny + 1e-12).all()


# ------------------------------------------------------------- no policy beats the optimum
def heuristic_action(key, state, weights, env):
    """Collect an adjacent item of positive value if there is one, else move at random."""
    offsets = jnp.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
    cells = state.agent_pos + offsets  # (4, 2)
    inside = ((cells >= 0) & (cells < jnp.array([env.height, env.width]))).all(1)
    cells = jnp.clip(cells, 0, jnp.array([env.height - 1, env.width - 1]))
    value = jnp.where(inside & (state.items[cells[:, 0], cells[:, 1]] > 0), 1.0, 0.0)
    value = value * weights[cells[:, 0], cells[:, 1]]
    return jnp.where(value.max() > 0, 4 + jnp.argmax(value), jax.random.randint(key, (), 0, 8))


@pytest.mark.parametrize(
    "kind, score",
    [
        ("random", {"preferences": [0.5, 0.5]}),
        ("heuristic", {"preferences": [0.5, 0.5]}),
        ("heuristic", {"preferences": [0.9, 0.1]}),
        ("heuristic", {"region_preferences": np.eye(2)}),
    ],
)
def test_policies_never_beat_the_optimum(kind, score):
    env, params = gpbppo.make("gather-2obj")
    horizon = 25 if "preferences" in score else 30
    keys = scenario_reset_keys(jax.random.PRNGKey(4), 256)
    states = reset_states(env, params, keys)
    if "preferences" in score:
        weights = preference_weights(states.items, score["preferences"])
    else:
        weights = region_weights(states.items, params.region_map, score["region_preferences"])

    def episode(key, state, weights):
        def step(state, key):
            if kind == "random":
                action = jax.random.randint(key, (), 0, 8)
            else:
                action = heuristic_action(key, state, weights, env)
            _, new, reward, _, _ = env.step(key, state, action, params)
            scored = (reward > 0).any() * weights[new.agent_pos[0], new.agent_pos[1]]
            return new, scored

        _, scores = jax.lax.scan(step, state, jax.random.split(key, horizon))
        return scores.sum()

    returns = jax.jit(jax.vmap(episode))(
        jax.random.split(jax.random.PRNGKey(5), 256),
        jax.tree.map(jnp.asarray, states),
        jnp.asarray(weights, jnp.float32),
    )
    optimum = optimum_of_episodes(env, params, states, horizon=horizon, **score).returns
    assert (np.asarray(returns) <= optimum + 1e-5).all()
    assert np.asarray(returns).mean() > (0.2 if kind == "random" else 1.5)


# ---------------------------------------------------- the same episodes as the evaluation
def collect_up_policy():
    """A policy that always takes ``collect-up``: its first step scores the item above."""
    config = PPOConfig(env_id="gather-2obj", **SMALL_NET)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(0), ppo.env.observation_shape)
    p = jax.tree.map(np.array, params)["params"]
    head = layer_names(ppo.network)["actor_output"]
    p[head] = {
        "kernel": np.zeros_like(p[head]["kernel"]),
        "bias": np.zeros_like(p[head]["bias"]),
    }
    p[head]["bias"][C_UP] = 100.0
    return policy_from_params(config, {"params": jax.tree.map(jnp.asarray, p)})


def item_above(states):
    """The objective (1-based, 0 for none) of the item above each agent ``(...,)``."""
    rows, cols = states.agent_pos[..., 0], states.agent_pos[..., 1]
    above = np.take_along_axis(
        states.items.reshape(*rows.shape, -1),
        (np.maximum(rows - 1, 0) * states.items.shape[-1] + cols)[..., None],
        axis=-1,
    )[..., 0]
    return np.where(rows > 0, above, 0)


def test_evaluation_episode_keys_follow_the_spec_formula():
    """docs/spec.md §4: episode ``e`` at preference index ``p`` of ``E`` per preference is
    ``fold_in(key, p E + e)`` (``p`` counted from ``first_index``)."""
    key = jax.random.PRNGKey(11)
    keys = evaluation_episode_keys(key, 3, 5, first_index=2)
    assert keys.shape == (3, 5, 2)
    for p, e in [(0, 0), (1, 3), (2, 4)]:
        np.testing.assert_array_equal(keys[p, e], jax.random.fold_in(key, (2 + p) * 5 + e))
    reset = evaluation_reset_keys(key, 3, 5, first_index=2)
    np.testing.assert_array_equal(reset[1, 3], jax.random.split(keys[1, 3])[0])


def test_evaluation_reset_keys_are_the_episodes_evaluate_plays():
    policy = collect_up_policy()
    prefs = np.array([[0.5, 0.5], [1.0, 0.0]])
    key = jax.random.PRNGKey(7)
    played = evaluate(policy, prefs, num_episodes=200, key=key, horizon=1, first_index=3)
    keys = evaluation_reset_keys(key, 2, 200, first_index=3)
    states = reset_states(policy.env, policy.env_params, keys)
    kind = item_above(states)  # (2, 200)
    expected = np.where(kind > 0, prefs[np.arange(2)[:, None], np.maximum(kind - 1, 0)], 0)
    np.testing.assert_allclose(played.returns, expected, atol=1e-6)
    assert (kind > 0).sum() > 20
    optimum = optimum_of_episodes(policy.env, policy.env_params, keys, prefs[:, None], 1)
    assert optimum.returns.shape == (2, 200)
    assert (played.returns <= optimum.returns + 1e-6).all()


def test_scenario_reset_keys_are_the_episodes_of_the_shift_protocols():
    policy = collect_up_policy()
    env, params = policy.env, policy.env_params
    key = jax.random.PRNGKey(8)
    states = reset_states(env, params, scenario_reset_keys(key, 64))
    rewards, _ = time_shift_rewards(
        policy.network,
        jax.tree.map(lambda x: x[None], policy.params),
        env,
        params,
        np.full((1, 2), 0.5),
        np.zeros(1, np.int32),
        64,
        key,
    )
    kind = item_above(states)
    np.testing.assert_array_equal(rewards[:, 0], np.eye(3)[kind][:, 1:])
    regions = region_shift_episodes(
        policy.network, policy.params, env, params, np.eye(2), [0.5, 0.5], 1, 1, 1, 64, key
    )
    region_of = np.asarray(params.region_map)
    present = np.stack(
        [
            [[((grid == k + 1) & (region_of == r)).sum() for k in range(2)] for r in range(2)]
            for grid in states.items
        ]
    )
    np.testing.assert_array_equal(regions.initial_items, present)


# ------------------------------------------------------------------------------ refusals
def test_bad_inputs_are_refused():
    env, params = gpbppo.make("gather-2obj")
    keys = scenario_reset_keys(jax.random.PRNGKey(0), 2)
    with pytest.raises(ValueError, match="sums to"):
        optimum_of_episodes(env, params, keys, [0.5, 0.6])
    with pytest.raises(ValueError, match="entries"):
        optimum_of_episodes(env, params, keys, [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="one of the two"):
        optimum_of_episodes(env, params, keys, [0.5, 0.5], region_preferences=np.eye(2))
    with pytest.raises(ValueError, match="one of the two"):
        optimum_of_episodes(env, params, keys)
    with pytest.raises(ValueError, match="one preference per region"):
        optimum_of_episodes(env, params, keys, region_preferences=np.eye(3))
    with pytest.raises(ValueError, match="region 1 preference"):
        optimum_of_episodes(env, params, keys, region_preferences=[[1.0, 0.0], [0.5, 0.6]])
    states = reset_states(env, params, keys)
    args = (np.asarray(params.walls), states.agent_pos, states.items)
    with pytest.raises(ValueError, match=">= 0"):
        optimal_returns(*args, -preference_weights(states.items, [0.5, 0.5]), 25)
    with pytest.raises(ValueError, match="horizon"):
        optimal_returns(*args, preference_weights(states.items, [0.5, 0.5]), -1)
    dst, dst_params = gpbppo.make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="gathering"):
        optimum_of_episodes(dst, dst_params, keys, [0.5, 0.5])
    crowded = np.ones((1, 6, 6), np.int32)
    crowded[0, 0, :2] = 0  # the agent's cell and one free cell: 34 items, all of value
    with pytest.raises(ValueError, match="limited to"):
        optimal_returns(np.zeros((6, 6), bool), [[0, 0]], crowded, crowded * 0.5, 40)
    nothing = optimal_plans(*args, preference_weights(states.items, [0.5, 0.5]), 0)
    assert nothing.actions.shape == (2, 0) and (nothing.returns == 0).all()
