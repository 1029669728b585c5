"""The dynamic programmes over collection orders behind ``evaluation.optimum``.

Each takes, per layout of a batch with ``n`` items of positive value, the steps from the start
to each item ``(B, n)``, between items ``(B, n, n)`` (wall-only shortest paths) and the items'
values ``(B, n)``, and returns an order of items to walk:

- ``held_karp``: the order of largest value within ``T`` steps, the exact optimum
  (``optimum``'s module docstring proves the model exact);
- ``discounted_orders``: the order of largest infinite-horizon discounted value, the thesis'
  objective (docs/spec.md §5.4);
- ``finite_discounted_orders``: the order of largest discounted value within ``T`` steps, the
  objective of a learner that observes time and treats the horizon as terminal.

Subsets are bit masks over the ``n`` items, processed layer by layer (by size).
"""

from __future__ import annotations

from functools import cache
from math import comb

import jax
import jax.numpy as jnp
import numpy as np

# bytes the finite-horizon discounted programme may hold for one layout (its table and one
# chunk's temporaries): 12 items over 25 steps take 20 MiB, 16 over 40 0.23 GiB, 18 (all of
# gather-3obj's) over 40 0.8 GiB
FINITE_TABLE_BUDGET = 1 << 30
# bytes of the temporaries of one chunk of a subset layer: the (T+1, L, m, m) gathers of the
# widest layers exceed the table itself (18 items: 2.6 GiB for layer 9), so layers are
# processed in chunks of subsets, which never depend on each other (their predecessors lie
# in smaller layers)
FINITE_CHUNK_BYTES = 64 * 2**20


def subsets_by_size(n: int) -> list[np.ndarray]:
    """The subsets of ``n`` items as bit masks, grouped by size: entry ``m`` is ``(C(n, m),)``."""
    subsets = np.arange(1 << n, dtype=np.int64)
    sizes = np.bitwise_count(subsets) if hasattr(np, "bitwise_count") else _popcount(subsets)
    order = np.argsort(sizes, kind="stable")
    return np.split(subsets[order], np.cumsum([comb(n, m) for m in range(n)]))


def _popcount(x: np.ndarray) -> np.ndarray:
    """Number of set bits of every entry of ``x`` (numpy < 2.0 has no ``bitwise_count``)."""
    count = np.zeros_like(x)
    while x.any():
        count += x & 1
        x = x >> 1
    return count


def held_karp(
    start_dist: np.ndarray, item_dist: np.ndarray, values: np.ndarray, horizon: int
) -> tuple[np.ndarray, list[list[int]]]:
    """Best value ``(B,)`` and one best order (item indices) per layout of a batch.

    Args:
        start_dist: ``(B, n)`` steps from the start to each item.
        item_dist: ``(B, n, n)`` steps from item ``i`` to item ``j``.
        values: ``(B, n)`` positive item values.
        horizon: ``T``.
    """
    batch, n = start_dist.shape
    best = np.zeros(batch)
    if n == 0:
        return best, [[] for _ in range(batch)]
    inf = horizon + 1  # "not within T"; a sum of two stays inside the dtype's range
    if 2 * inf > np.iinfo(np.uint16).max:
        raise ValueError(f"horizon {horizon} is too long for the programme (at most 32766)")
    dtype = np.uint8 if 2 * inf <= np.iinfo(np.uint8).max else np.uint16
    bits = 1 << np.arange(n)
    d = np.minimum(item_dist, inf).astype(dtype)  # (B, n, n)
    # f[b, j, S]: fewest steps that collect exactly S ending on j. Subsets on the last axis:
    # the min-plus step below is then n^2 flat passes over a layer, ~10x faster in numpy
    # than broadcasting over a trailing item axis.
    f = np.full((batch, n, 1 << n), inf, dtype)
    f[:, np.arange(n), bits] = np.minimum(start_dist, inf)
    best_set = np.zeros(batch, np.int64)
    everyone = np.arange(batch)
    for size, layer in enumerate(subsets_by_size(n)[1:], start=1):
        rows = np.take(f, layer, axis=2)  # (B, n, L), C-contiguous (f[:, :, layer] is not)
        reach = rows.min(1) <= horizon  # (B, L)
        member = (layer[:, None] & bits) != 0  # (L, n)
        set_values = np.where(reach, values @ member.T, -1.0)  # (B, L)
        top = set_values.argmax(1)
        better = set_values[everyone, top] > best
        best = np.where(better, set_values[everyone, top], best)
        best_set = np.where(better, layer[top], best_set)
        alive = reach.any(0)  # sets no layout reaches within T are never extended
        if size == n or not alive.any():
            break
        if not alive.all():  # a fresh gather: masking the last axis of rows is ~3x slower
            layer = layer[alive]
            rows = np.take(f, layer, axis=2)
        out = np.empty((batch, layer.size), dtype)
        tmp = np.empty_like(out)
        for j in range(n):
            # out[b, s] = min_i rows[b, i, s] + d[b, i, j]; (i not in S: rows is inf there)
            np.add(rows[:, 0], d[:, 0, j, None], out=out)
            for i in range(1, n):
                np.add(rows[:, i], d[:, i, j, None], out=tmp)
                np.minimum(out, tmp, out=out)
            lacking = (layer & bits[j]) == 0  # extend each set by an item it lacks
            f[:, j, layer[lacking] | bits[j]] = np.minimum(out[:, lacking], inf)
    orders = [_backtrack(f[b], d[b], int(best_set[b]), bits) for b in range(batch)]
    return best, orders


def discounted_orders(
    start_dist: np.ndarray, item_dist: np.ndarray, values: np.ndarray, gamma: float
) -> list[list[int]]:
    """The order (item indices) of largest infinite-horizon discounted value, per layout of a
    batch: the thesis' objective (``optimum``'s module docstring, "The thesis' objective").

    Args:
        start_dist: ``(B, n)`` steps from the start to each item (all reachable).
        item_dist: ``(B, n, n)`` steps from item ``i`` to item ``j``.
        values: ``(B, n)`` positive item values.
        gamma: the discount, in ``(0, 1)``.

    Returns ``B`` orders of all ``n`` items: with positive values every item is worth
    collecting eventually, only the order is chosen.
    """
    batch, n = start_dist.shape
    if n == 0:
        return [[] for _ in range(batch)]
    bits = 1 << np.arange(n)
    discount = (gamma ** item_dist.astype(np.float64)).astype(np.float32)  # (B, n, n)
    values = np.asarray(values, np.float32)
    table_of = _discounted_table(n)
    orders = []
    for b in range(batch):
        table = np.asarray(table_of(discount[b], values[b]))  # (n, 2^n)
        left, order = (1 << n) - 1, []
        reach = (gamma ** start_dist[b].astype(np.float64)).astype(np.float32)
        while left:
            members = np.flatnonzero(left & bits)
            gain = reach[members] * (values[b, members] + table[members, left ^ bits[members]])
            i = int(members[np.argmax(gain)])
            order.append(i)
            left ^= int(bits[i])
            reach = discount[b, i]
        orders.append(order)
    return orders


@cache
def _discounted_table(n: int):
    """The compiled programme of ``discounted_orders`` for ``n`` items: ``(discount (n, n),
    values (n,)) -> table (n, 2^n)``, ``table[j, U]`` the discounted value from item ``j``
    (just collected) with the set ``U`` left, float32.

    Subset layers by size, each a fixed gather from the one below: for a set ``U`` of size
    ``m`` (``members (L, m)``, the rest ``U - i`` of each member ``i``), ``table[j, U] =
    max_i discount[j, i] (values[i] + table[i, U - i])``. A set of all ``n`` is only left
    from the start, so the layers stop at ``n - 1``. Compiled by XLA, the product and the max
    fuse: 4x faster than numpy's temporaries for ``n = 12`` (measured on the 2-core machine)."""
    bits = 1 << np.arange(n)
    layers = []
    for layer in subsets_by_size(n)[1:-1]:
        members = np.nonzero((layer[:, None] & bits) != 0)[1].reshape(layer.size, -1)
        layers.append((layer, members, layer[:, None] ^ bits[members]))

    @jax.jit
    def table_of(discount: jax.Array, values: jax.Array) -> jax.Array:
        table = jnp.zeros((n, 1 << n), jnp.float32)
        for layer, members, rest in layers:
            gain = values[members] + table[members, rest]  # (L, m)
            table = table.at[:, layer].set((discount[:, members] * gain[None]).max(-1))
        return table

    return table_of


def finite_discounted_orders(
    start_dist: np.ndarray,
    item_dist: np.ndarray,
    values: np.ndarray,
    gamma: float,
    horizon: int,
) -> list[list[int]]:
    """The order (item indices) of largest discounted value counted within ``horizon`` steps,
    per layout of a batch: the objective of a learner that observes the time to go and treats
    the horizon as terminal (``observe_time``; ``optimum``'s module docstring, "A learner that
    observes time").

    Args:
        start_dist: ``(B, n)`` steps from the start to each item (all within ``horizon``).
        item_dist: ``(B, n, n)`` steps from item ``i`` to item ``j``.
        values: ``(B, n)`` positive item values.
        gamma: the discount, in ``(0, 1]``.
        horizon: ``T``.

    Returns ``B`` orders, each ending within ``T`` steps (possibly fewer than ``n`` items:
    the horizon ends the episode).
    """
    batch, n = start_dist.shape
    if n == 0:
        return [[] for _ in range(batch)]
    bits = 1 << np.arange(n)
    # the reward of an item collected after a steps is discounted by gamma^(a - 1)
    discount = (gamma ** (np.arange(horizon + 1, dtype=np.float64) - 1.0)).astype(np.float32)
    dist = np.minimum(item_dist, horizon + 1).astype(np.int32)
    first = np.minimum(start_dist, horizon + 1).astype(np.int32)
    table_of = _finite_discounted_table(n, horizon)
    orders = []
    for b in range(batch):
        values_b = np.asarray(values[b], np.float32)
        table = np.asarray(table_of(first[b], dist[b], values_b, discount))  # (T+1, 2^n, n)
        t, subset, j = np.unravel_index(int(np.argmax(table)), table.shape)
        if table[t, subset, j] <= 0:  # no item within reach
            orders.append([])
            continue
        order = [int(j)]
        while subset != bits[j]:  # the predecessor whose value plus j's reward gives the entry
            gain = discount[t] * values_b[j]
            rest = subset ^ int(bits[j])
            before = t - dist[b, :, j]  # (n,) when each other item was reached
            ok = (before >= 0) & ((rest & bits) != 0)
            candidates = np.where(ok, table[np.maximum(before, 0), rest, np.arange(n)], -np.inf)
            i = int(np.argmax(candidates + gain))
            t, subset, j = int(before[i]), rest, i
            order.append(j)
        orders.append(order[::-1])
    return orders


def finite_table_bytes(n: int, horizon: int) -> int:
    """Bytes ``_finite_discounted_table`` holds for ``n`` items: its float32 table and the
    temporaries of its largest chunk (about four float32 ``(T+1, L, m, m)`` gathers)."""
    chunk = max((_chunk_rows(comb(n, m), m, horizon) * m * m for m in range(2, n + 1)), default=0)
    return 4 * (horizon + 1) * ((1 << n) * n + 4 * chunk)


def _chunk_rows(rows: int, size: int, horizon: int) -> int:
    """Subsets of one layer (``rows`` of them, ``size`` items each) processed at once: as many
    as keep four float32 ``(T+1, L, m, m)`` temporaries within ``FINITE_CHUNK_BYTES``."""
    per_row = 16 * (horizon + 1) * size * size
    return max(1, min(rows, FINITE_CHUNK_BYTES // per_row))


@cache
def _finite_discounted_table(n: int, horizon: int):
    """The compiled programme of ``finite_discounted_orders`` for ``n`` items and ``T =
    horizon``: ``(start (n,), dist (n, n), values (n,), discount (T+1,)) -> table (T+1, 2^n,
    n)``, ``table[t, S, j]`` the largest discounted value of an order that collects exactly the
    set ``S``, ending on ``j`` after ``t`` steps (``-1`` where no order does).

    Subset layers by size, each in chunks (``FINITE_CHUNK_BYTES``): for a set ``S`` with member
    ``j`` and the rest ``R = S - j``,
    ``table[t, S, j] = max_{i in R} table[t - d(i, j), R, i] + discount[t] v_j``. The time
    axis is what Held-Karp's "fewest steps" cannot replace here: a slower order to the same
    ``(S, j)`` may have collected its values earlier."""
    bits = 1 << np.arange(n)
    times = np.arange(horizon + 1)
    layers = []  # (subsets, their members, each without one member), one entry per chunk
    for size, layer in enumerate(subsets_by_size(n)[2:], start=2):
        members = np.nonzero((layer[:, None] & bits) != 0)[1].reshape(layer.size, -1)
        rest = layer[:, None] ^ bits[members]
        step = _chunk_rows(layer.size, size, horizon)
        for first in range(0, layer.size, step):
            chunk = slice(first, first + step)
            layers.append((layer[chunk], members[chunk], rest[chunk]))
    unreached = np.float32(-1.0)

    @jax.jit
    def table_of(start, dist, values, discount):
        table = jnp.full((horizon + 1, 1 << n, n), unreached, jnp.float32)
        within = start <= horizon
        table = table.at[jnp.minimum(start, horizon), bits, jnp.arange(n)].set(
            jnp.where(within, discount[jnp.minimum(start, horizon)] * values, unreached)
        )
        for layer, members, rest in layers:
            size = members.shape[1]
            # the last item j = members[:, a], its predecessor i = members[:, c] (c != a)
            d = dist[members[:, None, :], members[:, :, None]]  # (L, a, c): d(i, j)
            before = times[:, None, None, None] - d[None]  # (T+1, L, a, c)
            prev = table[
                jnp.maximum(before, 0), rest[None, :, :, None], members[None, :, None, :]
            ]  # (T+1, L, a, c): table[t - d(i, j), S - j, i]
            valid = (before >= 0) & (prev >= 0) & ~np.eye(size, dtype=bool)[None, None]
            best = jnp.where(valid, prev, -jnp.inf).max(-1)  # (T+1, L, a)
            gain = discount[:, None, None] * values[members][None]  # (T+1, L, a)
            entry = jnp.where(jnp.isfinite(best), best + gain, unreached)
            table = table.at[:, layer[:, None], members].set(entry)
        return table

    return table_of


def _backtrack(f: np.ndarray, d: np.ndarray, subset: int, bits: np.ndarray) -> list[int]:
    """One order (item indices) that collects ``subset`` in ``min_j f[j, subset]`` steps, from
    one layout's table ``f (n, 2^n)`` and distances ``d (n, n)``."""
    if subset == 0:
        return []
    j = int(np.argmin(f[:, subset]))
    order = [j]
    while subset != bits[j]:
        prev = subset ^ int(bits[j])
        cost = f[:, prev].astype(np.int64) + d[:, j]
        i = int(np.flatnonzero(cost == f[j, subset])[0])
        subset, j = prev, i
        order.append(j)
    return order[::-1]
