"""The exact optimum of a gathering episode: the best return any policy can reach on its layout.

Problem. An episode of ``T`` steps starts from a layout (walls, the agent's cell, the items);
item ``i`` is worth ``v_i >= 0`` (``w_k`` of its objective ``k``, or in the region-shift
protocol ``region_preferences[region of its cell, k]``: the agent steps into the item's cell to
collect it, and the item is scored by that cell's region). The return is the sum of ``v_i``
over the items collected. Wanted: the maximum over all action sequences, per layout.

Why a dynamic programme over collection orders with wall-only distances is exact.

1. *Items never block.* A move into an item's cell leaves the agent in place, but the collect
   action towards that cell enters it in one step (removing the item). So every step of a walk
   on the grid without walls (up/down/left/right, never into a wall or off the grid) can be
   taken: as a move into an empty cell, as a collect into an item's cell. A trajectory of the
   environment is such a walk with possibly wasted steps (blocked moves, collects towards
   nothing), and the items it collects are exactly the item cells the walk visits.
2. *Collecting never hurts.* Values are ``>= 0``, so the return of a walk is the value of the
   set of item cells it visits, and more visited items never score less.
3. *Upper bound.* Let a trajectory of at most ``T`` steps visit the items of positive value
   ``i_1, ..., i_m`` (in the order of first visit). The walk from the start to ``i_1`` and
   from each ``i_k`` to ``i_{k+1}`` is at least the wall-only shortest-path distance ``d``, so
   ``d(s, i_1) + sum_k d(i_k, i_{k+1}) <= T`` and the order ``(i_1, ..., i_m)`` is feasible for
   the programme below, with the trajectory's return as its value.
4. *Achievability.* Conversely a feasible order is walked along shortest paths (an item passed
   on the way is collected, which by 2. can only add, and a later visit to its now-empty cell
   is a plain move): its return is at least the order's value, in at most ``T`` steps.
5. *Zero-value items* change nothing: by 1. they are no obstacle (walked through, collected for
   nothing), and dropping them from an order only shortens it (triangle inequality). Items
   farther than ``T`` from the start can never be reached. Both are left out of the programme.

So the optimum is the value of the best order of the ``n`` remaining items with total
wall-only distance ``<= T``: Held-Karp's programme ``f[S, j]`` = the fewest steps that collect
exactly the set ``S`` ending on ``j``, ``f[S, j] = min_i f[S - j, i] + d(i, j)``, computed
subset size by subset size; the optimum is the largest ``sum_{i in S} v_i`` over the sets ``S``
with ``min_j f[S, j] <= T``. Sets no longer reachable within ``T`` are pruned layer by layer.
Cost ``O(2^n n^2)`` per layout, vectorised over the layouts with the same ``n``: on the
2-core development machine (loaded) 1000 gather-2obj episodes (``n = 12``) take ~2 s, a
gather-3obj episode with all 18 items in play ~0.2 s; a zero weight or the region shift's
scoring leaves ~6 items and takes milliseconds. ``n`` is capped at ``MAX_ITEMS``. Negative
values would break 2. (passing an item would cost its value) and are refused.

The thesis' objective (docs/spec.md §5.4). Without time in the observation and with the
truncation at ``T`` bootstrapped, the thesis' learner maximises the infinite-horizon
discounted return ``sum_t gamma^t r_t`` of a stationary policy. On a layout (deterministic,
items collected by stepping in) such a policy is an order of the items of positive value walked
along shortest paths, collecting item ``i`` after ``a_i`` steps for ``gamma^(a_i - 1) v_i``;
``gamma=`` gives the order of largest discounted value (``discounted_orders``: ``V[j, U] =
max_{i in U} gamma^d(j, i) (v_i + V[i, U - i])`` over the item ``j`` just collected and the set
``U`` left, every reachable item included, since one beyond ``T`` still pulls the order) and
scores it over the real ``T`` steps: the best any learner of that objective can return, its
own cap. Passing an item on the way to another never beats visiting it first (the same steps,
an earlier reward), so the order agrees with its walk. The table is float32 and compiled
(XLA), ``O(2^n n^2)`` per layout: 1000 gather-2obj layouts in ~20 s, 0.4-2 s per gather-3obj
layout with all 18 items in play (2-core machine, two to three other jobs beside).

A learner that observes time (``PPOConfig.observe_time``: the time to go is an input, the
horizon terminal) maximises another objective, the return discounted within the ``T`` steps.
Its plans are orders too, but Held-Karp's "fewest steps to ``(S, j)``" no longer summarises a
partial order (a slower one may have collected its values earlier), so the programme
(``orders.finite_discounted_orders``) keeps the step reached: ``table[t, S, j]``, ``O(T 2^n
n^2)``; 1000 gather-2obj layouts take ~25 s, a gather-3obj layout with all 18 items in play
8-17 s after a compilation of ~1 minute (its table, 0.72 GiB, is built in chunks of subsets to
stay within ``orders.FINITE_TABLE_BUDGET``). At ``gamma`` 0.995 its plans reach 99.9-100% of
the optimum on gather-2obj: that objective costs almost nothing, unlike the thesis' one.

``optimum_of_episodes`` computes it for the very episodes a policy plays: it resets the
environment with the keys ``evaluation.rollout.evaluate`` (or the shifting-preference
scenarios) use (``evaluation_reset_keys``, ``scenario_reset_keys``), so a policy's return can
be read as a fraction of the optimum of its own episodes, paired.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from math import comb

import jax
import numpy as np

from gpbppo.envs.gathering import EnvParams, EnvState, GatheringEnv
from gpbppo.evaluation.orders import (
    FINITE_TABLE_BUDGET,
    discounted_orders,
    finite_discounted_orders,
    finite_table_bytes,
    held_karp,
)
from gpbppo.preferences import validate_preference

# (row, col) offsets of the actions up, down, left, right (moves 0-3, collects 4-7)
_OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1))
# bytes the programme may hold at once over a batch of layouts (tables plus temporaries)
_MEMORY_BUDGET = 256 * 2**20
# the most items of positive value within reach of one layout: the table is 2^n x n entries
MAX_ITEMS = 22


@dataclass(frozen=True)
class OptimalPlans:
    """The optimum of ``E`` layouts and one optimal plan for each (leading shape ``batch``).

    Attributes:
        returns: ``(*batch,)`` float64, the optimal return of each layout.
        objective_counts: ``(*batch, K)`` int32, items of each objective the plan collects
            (items of zero value collected on its way included).
        actions: ``(*batch, T)`` int32, the plan's actions (moves 0-3 into empty cells,
            collects 4-7 into item cells); ``-1`` after the plan ends, where any action does:
            no item of positive value is left within reach.
        num_steps: ``(*batch,)`` int32, the plan's length (``<= T``).
    """

    returns: np.ndarray
    objective_counts: np.ndarray
    actions: np.ndarray
    num_steps: np.ndarray


# ----------------------------------------------------------------------------- distances
def cell_distances(walls: np.ndarray) -> np.ndarray:
    """Shortest-path lengths ``(H*W, H*W)`` int32 between cells (row-major), moving up, down,
    left and right around ``walls (H, W)``; ``-1`` where no path exists (or a cell is a wall).

    A breadth-first search from every cell at once: one dilation of all the reached sets per
    step, ``O(diameter * (H W)^2)``.
    """
    walls = np.asarray(walls, bool)
    height, width = walls.shape
    cells = height * width
    free = ~walls
    dist = np.full((cells, height, width), -1, np.int32)
    reached = np.zeros((cells, height, width), bool)
    sources = np.flatnonzero(free.reshape(-1))
    reached[sources, sources // width, sources % width] = True
    dist[reached] = 0
    frontier = reached.copy()
    step = 0
    while frontier.any():
        step += 1
        grown = np.zeros_like(frontier)
        grown[:, 1:, :] |= frontier[:, :-1, :]
        grown[:, :-1, :] |= frontier[:, 1:, :]
        grown[:, :, 1:] |= frontier[:, :, :-1]
        grown[:, :, :-1] |= frontier[:, :, 1:]
        frontier = grown & free & ~reached
        reached |= frontier
        dist[frontier] = step
    return dist.reshape(cells, cells)


# ------------------------------------------------------------------------------- weights
def preference_weights(items: np.ndarray, preference: np.ndarray) -> np.ndarray:
    """Value ``(..., H, W)`` float64 of every cell's item under ``preference`` ``(K,)`` or
    ``(..., K)`` (one per layout): ``w_k`` for an item of objective ``k``, 0 on empty cells.
    ``items (..., H, W)`` holds 0 or ``k + 1`` (``EnvState.items``)."""
    items = np.asarray(items)
    w = np.asarray(preference, np.float64)
    w = np.broadcast_to(w, (*items.shape[:-2], w.shape[-1]))
    padded = np.concatenate([np.zeros((*w.shape[:-1], 1)), w], axis=-1)  # index 0: no item
    flat = items.reshape(*items.shape[:-2], -1)
    return np.take_along_axis(padded, flat, axis=-1).reshape(items.shape)


def region_weights(
    items: np.ndarray, region_map: np.ndarray, region_preferences: np.ndarray
) -> np.ndarray:
    """Value ``(..., H, W)`` float64 of every cell's item in the region-shift protocol (docs/spec.md
    §4.5, as ``scenarios.region_shift_episodes`` scores it): an item of objective ``k`` in a
    cell of region ``r`` is worth ``region_preferences[r, k]``."""
    items = np.asarray(items)
    region_map = np.asarray(region_map)
    prefs = np.asarray(region_preferences, np.float64)  # (R, K)
    padded = np.concatenate([np.zeros((prefs.shape[0], 1)), prefs], axis=1)  # (R, 1 + K)
    return padded[np.broadcast_to(region_map, items.shape), items]


def _neighbours(walls: np.ndarray) -> np.ndarray:
    """``(H*W, 4)``: the cell one step from each cell in each direction of ``_OFFSETS`` (the
    environment's moves 0-3), or -1 where that is a wall or beyond the border."""
    height, width = walls.shape
    rows, cols = np.divmod(np.arange(height * width), width)
    out = np.full((height * width, len(_OFFSETS)), -1, np.int64)
    for direction, (dr, dc) in enumerate(_OFFSETS):
        r, c = rows + dr, cols + dc
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        cell = np.where(inside, r * width + c, 0)
        out[:, direction] = np.where(inside & ~walls.reshape(-1)[cell], cell, -1)
    return out


_OUT_OF_REACH = 1 << 40  # a count of cells no path reaches


def _least_waste_to(
    neighbours: np.ndarray, dist: np.ndarray, target: int, waste: np.ndarray
) -> np.ndarray:
    """``(H*W,)``: over the shortest paths from each cell to ``target``, the fewest cells of
    ``waste`` (bool ``(H*W,)``) entered on the way (``target`` counted, the cell itself not);
    a large number where ``target`` is out of reach. Layer by layer of the distance to it."""
    to_target = dist[:, target]
    least = np.full(len(to_target), _OUT_OF_REACH, np.int64)
    least[target] = 0
    step_cost = waste.astype(np.int64)
    valid = neighbours >= 0
    safe = np.where(valid, neighbours, 0)
    for layer in range(1, int(to_target.max(initial=0)) + 1):
        cells = np.flatnonzero(to_target == layer)
        nearer = valid[cells] & (to_target[safe[cells]] == layer - 1)
        through = step_cost[safe[cells]] + least[safe[cells]]
        least[cells] = np.where(nearer, through, _OUT_OF_REACH).min(axis=1)
    return least


def _walk(
    neighbours: np.ndarray,
    dist: np.ndarray,
    start: int,
    items: np.ndarray,
    weights: np.ndarray,
    targets: list[int],
    counts: np.ndarray,
    max_steps: int,
) -> tuple[list[int], list[int]]:
    """Actions that visit the cells ``targets`` in order along shortest paths, cut after
    ``max_steps``, and the item cells they collect. ``neighbours``: ``_neighbours(walls)``;
    ``items`` (flat ``(H*W,)``) is copied;
    ``counts (K,)`` counts the items collected on the way.

    Of the shortest paths of each leg, the walk takes one that enters the fewest items of no
    value (``weights (H*W,)`` 0; ties: the first direction of ``_OFFSETS``): collecting them
    costs nothing, so an optimal plan is indifferent to them; its count of them is then the
    fewest its order's legs need, one leg at a time (the reference for a policy's
    off-preference items; another optimal order may need fewer)."""
    items = items.copy()
    no_waste = np.zeros(len(items), np.int64)
    pos, actions, collected = start, [], []
    for target in targets:
        if pos == target:
            continue
        waste = (items > 0) & (weights <= 0)
        # only a leg with an item of no value on one of its shortest paths needs the count
        # (most legs have none: the walk is then the first-direction one, and as fast)
        via = dist[pos] + dist[:, target]
        on_path = waste & (dist[pos] >= 0) & (dist[:, target] >= 0) & (via == dist[pos, target])
        least = _least_waste_to(neighbours, dist, target, waste) if on_path.any() else no_waste
        while pos != target:
            if len(actions) == max_steps:
                return actions, collected
            direction, pos = _step_towards(neighbours, dist, pos, target, least, items, weights)
            if items[pos] > 0:  # a collect enters the item's cell; a move would be blocked
                counts[items[pos] - 1] += 1
                collected.append(pos)
                items[pos] = 0
                direction += 4
            actions.append(direction)
    return actions, collected


def _step_towards(
    neighbours: np.ndarray,
    dist: np.ndarray,
    pos: int,
    target: int,
    least: np.ndarray,
    items: np.ndarray,
    weights: np.ndarray,
) -> tuple[int, int]:
    """The direction (0-3) from cell ``pos`` one step nearer ``target`` along a shortest path
    that enters the fewest items of no value (``least``: ``_least_waste_to``), and its cell.
    ``least`` was computed at the leg's start; the items this leg collects are off its path's
    remaining cells, so it stays exact."""
    best, choice = None, None
    for direction, cell in enumerate(neighbours[pos]):
        if cell < 0 or dist[cell, target] != dist[pos, target] - 1:
            continue
        cost = int(items[cell] > 0 and weights[cell] <= 0) + int(least[cell])
        if best is None or cost < best:
            best, choice = cost, (direction, int(cell))
    if choice is None:
        raise AssertionError(f"no shortest-path step from cell {pos} towards cell {target}")
    return choice


def optimal_plans(
    walls: np.ndarray,
    agent_pos: np.ndarray,
    items: np.ndarray,
    item_weights: np.ndarray,
    horizon: int,
    num_objectives: int | None = None,
    gamma: float | None = None,
    horizon_terminal: bool = False,
) -> OptimalPlans:
    """The optimal return of each of ``E`` layouts within ``horizon`` steps, with a plan; or,
    with ``gamma``, the plan of a discounted objective and what it returns within ``horizon``.

    Args:
        walls: ``(H, W)`` bool, shared by all layouts.
        agent_pos: ``(E, 2)`` the agent's (row, column) at the start.
        items: ``(E, H, W)`` 0 or ``k + 1`` for an item of objective ``k`` (``EnvState.items``).
        item_weights: ``(E, H, W)`` the value of each cell's item (``preference_weights``,
            ``region_weights``); ``>= 0``, ignored on cells without an item.
        horizon: ``T``, the number of steps.
        num_objectives: ``K`` for ``objective_counts`` (default: the largest item kind).
        gamma: None, the optimum (Held-Karp over the items within reach of ``horizon``); or
            a discount in ``(0, 1)``: the order of largest infinite-horizon discounted value
            over every reachable item (``discounted_orders``), walked for ``horizon`` steps,
            its return the values it collects in them. The thesis' learner optimises that
            objective, so it is the best such a learner can do (docs/spec.md §5.4).
        horizon_terminal: with ``gamma``, the discounted return counted within ``horizon``
            steps only (``finite_discounted_orders``; ``gamma`` in ``(0, 1]``): the objective
            of a learner that observes the time to go and treats the horizon as terminal
            (``PPOConfig.observe_time``), over the items within reach of ``horizon``.

    Returns ``OptimalPlans`` with leading shape ``(E,)``.
    """
    walls = np.asarray(walls, bool)
    agent_pos = np.asarray(agent_pos, np.int64).reshape(-1, 2)
    items = np.asarray(items, np.int64).reshape(-1, *walls.shape)
    weights = np.asarray(item_weights, np.float64).reshape(items.shape)
    num_layouts = items.shape[0]
    horizon = int(horizon)
    if horizon < 0:
        raise ValueError(f"horizon must be >= 0, got {horizon}")
    if horizon_terminal and gamma is None:
        raise ValueError("horizon_terminal needs gamma: it is a discounted objective")
    if gamma is not None and horizon_terminal and not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1] for the finite-horizon objective, got {gamma}")
    if gamma is not None and not horizon_terminal and not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma must be in (0, 1) for the discounted objective, got {gamma}")
    if agent_pos.shape[0] != num_layouts:
        raise ValueError(f"{agent_pos.shape[0]} agent positions for {num_layouts} layouts")
    weights = np.where(items > 0, weights, 0.0)
    if not np.isfinite(weights).all() or (weights < 0).any():
        raise ValueError(
            "item weights must be finite and >= 0 (an item of negative value would block the "
            "path: the programme's exactness needs collecting to never hurt)"
        )
    if num_objectives is None:
        num_objectives = max(int(items.max(initial=0)), 1)
    width = walls.shape[1]
    dist = cell_distances(walls)
    reach = np.where(dist < 0, horizon + 1, dist)  # unreachable: never within T
    start = agent_pos[:, 0] * width + agent_pos[:, 1]  # (E,)
    flat_items = items.reshape(num_layouts, -1)
    flat_weights = weights.reshape(num_layouts, -1)

    # the items worth visiting: positive value, within T of the start (docstring, point 5);
    # the infinite-horizon objective knows no T: every reachable item pulls its order
    infinite = gamma is not None and not horizon_terminal
    within = dist[start] >= 0 if infinite else reach[start] <= horizon
    wanted = (flat_weights > 0) & within  # (E, H*W)
    cells = [np.flatnonzero(row) for row in wanted]
    sizes = np.array([len(c) for c in cells])
    if sizes.max(initial=0) > MAX_ITEMS:
        raise ValueError(
            f"a layout has {sizes.max()} items of positive value within reach; the exact "
            f"programme takes 2^n n^2 steps and is limited to n <= {MAX_ITEMS}"
        )
    if horizon_terminal and finite_table_bytes(int(sizes.max(initial=0)), horizon) > (
        FINITE_TABLE_BUDGET
    ):
        raise ValueError(
            f"a layout has {sizes.max()} items of positive value within reach of {horizon} "
            f"steps; the finite-horizon discounted programme holds (T+1) 2^n n values and is "
            f"limited to {FINITE_TABLE_BUDGET // 2**20} MiB"
        )
    returns = np.zeros(num_layouts)
    orders: list[list[int]] = [[] for _ in range(num_layouts)]
    for n in map(int, np.unique(sizes)):
        group = np.flatnonzero(sizes == n)
        # Held-Karp's f (up to 2 bytes an entry) and the widest layer's temporaries; the
        # discounted programme holds its table in XLA, one layout at a time
        per_layout = (1 << n) * n * 2 + 16 * comb(n, n // 2) * n
        chunk = max(1, _MEMORY_BUDGET // max(per_layout, 1))
        for first in range(0, len(group), chunk):
            index = group[first : first + chunk]
            item_cells = np.stack([cells[e] for e in index]).reshape(len(index), n)
            start_dist = reach[start[index, None], item_cells]  # (B, n)
            item_dist = reach[item_cells[:, :, None], item_cells[:, None, :]]  # (B, n, n)
            values = np.take_along_axis(flat_weights[index], item_cells, axis=1)
            if gamma is None:
                best, best_orders = held_karp(start_dist, item_dist, values, horizon)
                returns[index] = best
            elif horizon_terminal:
                best_orders = finite_discounted_orders(
                    start_dist, item_dist, values, gamma, horizon
                )
            else:
                best_orders = discounted_orders(start_dist, item_dist, values, gamma)
            for e, order in zip(index, best_orders, strict=True):
                orders[e] = [int(cells[e][i]) for i in order]

    counts = np.zeros((num_layouts, num_objectives), np.int32)
    actions = np.full((num_layouts, horizon), -1, np.int32)
    num_steps = np.zeros(num_layouts, np.int32)
    neighbours = _neighbours(walls)
    for e in range(num_layouts):
        plan, collected = _walk(
            neighbours,
            dist,
            int(start[e]),
            flat_items[e],
            flat_weights[e],
            orders[e],
            counts[e],
            horizon,
        )
        actions[e, : len(plan)] = plan
        num_steps[e] = len(plan)
        if gamma is not None:
            returns[e] = flat_weights[e, collected].sum()
    return OptimalPlans(returns, counts, actions, num_steps)


def optimal_returns(
    walls: np.ndarray,
    agent_pos: np.ndarray,
    items: np.ndarray,
    item_weights: np.ndarray,
    horizon: int,
) -> np.ndarray:
    """The optimal return ``(E,)`` of each layout (``optimal_plans`` without the plans'
    fields; same arguments)."""
    return optimal_plans(walls, agent_pos, items, item_weights, horizon).returns


# --------------------------------------------------------------- the episodes a policy plays
def evaluation_episode_keys(
    key: jax.Array, num_preferences: int, num_episodes: int, first_index: int = 0
) -> jax.Array:
    """Episode keys ``(P, E, 2)`` of ``evaluation.rollout.evaluate`` (docs/spec.md §4): episode
    ``e`` at preference ``p`` is ``fold_in(key, (first_index + p) * E + e)``. The one place the
    evaluation's keys are derived: ``evaluate`` plays these, ``evaluation_reset_keys`` resets
    their layouts."""
    index = (first_index + np.arange(num_preferences))[:, None] * num_episodes + np.arange(
        num_episodes
    )
    index = np.asarray(index.reshape(-1), np.int32)
    flat = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, index)
    return flat.reshape(num_preferences, num_episodes, *flat.shape[1:])


def evaluation_reset_keys(
    key: jax.Array, num_preferences: int, num_episodes: int, first_index: int = 0
) -> jax.Array:
    """Reset keys ``(P, E, 2)`` of the episodes ``evaluation.rollout.evaluate`` plays: the first
    half of ``split`` of each of ``evaluation_episode_keys`` (as ``episodes.run_episodes``
    splits an episode's key)."""
    episodes = evaluation_episode_keys(key, num_preferences, num_episodes, first_index)
    flat = episodes.reshape(-1, *episodes.shape[2:])
    reset = jax.vmap(lambda k: jax.random.split(k)[0])(flat)
    return reset.reshape(num_preferences, num_episodes, *reset.shape[1:])


def scenario_reset_keys(key: jax.Array, num_episodes: int) -> jax.Array:
    """Reset keys ``(E, 2)`` of the episodes of ``scenarios.time_shift_rewards`` and
    ``scenarios.region_shift_episodes``: the first half of ``split(split(key, E)[e])``."""
    return jax.vmap(lambda k: jax.random.split(k)[0])(jax.random.split(key, num_episodes))


def reset_states(env: GatheringEnv, params: EnvParams, reset_keys: jax.Array) -> EnvState:
    """The initial states of the episodes reset with ``reset_keys (..., 2)`` (leaves with the
    keys' leading shape)."""
    if jax.dtypes.issubdtype(reset_keys.dtype, jax.dtypes.prng_key):  # typed: as raw data
        reset_keys = jax.random.key_data(reset_keys)
    keys = np.asarray(reset_keys)
    batch = keys.shape[:-1]
    states = _reset_batch(env, keys.reshape(-1, keys.shape[-1]), params)
    return jax.tree.map(lambda x: np.asarray(x).reshape(*batch, *x.shape[1:]), states)


@partial(jax.jit, static_argnums=0)
def _reset_batch(env: GatheringEnv, keys: jax.Array, params: EnvParams) -> EnvState:
    """``env.reset`` over keys ``(N, 2)``; compiled once per environment and batch size."""
    return jax.vmap(env.reset, in_axes=(0, None))(keys, params)[1]


def optimum_of_episodes(
    env: GatheringEnv,
    params: EnvParams,
    episodes: EnvState | jax.Array,
    preferences=None,
    horizon: int | None = None,
    region_preferences=None,
    gamma: float | None = None,
    horizon_terminal: bool = False,
) -> OptimalPlans:
    """The optimum of the episodes a policy played, with one optimal plan each (or, with
    ``gamma``, the plan of the thesis' objective: ``optimal_plans``).

    Args:
        env, params: a gathering environment (``gpbppo.make``).
        episodes: initial states (an ``EnvState`` with leading shape ``batch``) or their reset
            keys ``(*batch, 2)`` (``evaluation_reset_keys``, ``scenario_reset_keys``).
        preferences: ``(K,)`` or ``(*batch, K)`` (broadcast), each on the simplex; the item
            of objective ``k`` is worth ``w_k``. Leave out with ``region_preferences``.
        horizon: steps per episode (default ``params.max_steps``; the shifting-preference
            protocols run longer, e.g. 30 on gather-2obj).
        region_preferences: ``(R, K)``, one preference per region of ``params.region_map``
            (the region shift's, docs/spec.md §4.5; ``scenarios.region_preferences(env_id)`` for the
            presets): an item is worth its objective's weight in its cell's region.
        gamma: None, or the discount of the thesis' objective (``optimal_plans``).
        horizon_terminal: with ``gamma``, the objective of a learner that observes time
            (``optimal_plans``).

    Returns ``OptimalPlans`` with leading shape ``batch``.
    """
    if not isinstance(env, GatheringEnv):
        raise ValueError(
            f"the exact optimum is defined for the gathering grids, not {type(env).__name__}"
        )
    states = episodes if isinstance(episodes, EnvState) else reset_states(env, params, episodes)
    items = np.asarray(states.items)
    agent_pos = np.asarray(states.agent_pos)
    batch = items.shape[:-2]
    horizon = int(params.max_steps) if horizon is None else int(horizon)
    if (preferences is None) == (region_preferences is None):
        raise ValueError("give preferences or region_preferences (one of the two)")
    if region_preferences is not None:
        region_map = np.asarray(params.region_map)
        prefs = np.asarray(region_preferences, np.float64)
        num_regions = int(region_map.max()) + 1
        if prefs.ndim != 2 or prefs.shape[0] != num_regions:
            raise ValueError(
                f"region_preferences has shape {prefs.shape}, expected ({num_regions}, "
                f"{env.num_objectives}): one preference per region"
            )
        for r, row in enumerate(prefs):
            validate_preference(row, env.num_objectives, name=f"region {r} preference")
        weights = region_weights(items, region_map, prefs)
    else:
        w = np.asarray(preferences, np.float64)
        for row in w.reshape(-1, w.shape[-1]):
            validate_preference(row, env.num_objectives)
        weights = preference_weights(items, w)
    plans = optimal_plans(
        np.asarray(params.walls),
        agent_pos.reshape(-1, 2),
        items.reshape(-1, *items.shape[-2:]),
        weights.reshape(-1, *items.shape[-2:]),
        horizon,
        num_objectives=env.num_objectives,
        gamma=gamma,
        horizon_terminal=horizon_terminal,
    )
    return OptimalPlans(
        returns=plans.returns.reshape(batch),
        objective_counts=plans.objective_counts.reshape(*batch, -1),
        actions=plans.actions.reshape(*batch, horizon),
        num_steps=plans.num_steps.reshape(batch),
    )
