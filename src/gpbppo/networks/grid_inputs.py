"""What the grid network sees (docs/spec.md §3.6): the thesis' preference planes, the ways the
preference can also enter (``PREFERENCE_INPUTS``: a plane of item values, item planes scaled by
``w``; FiLM by ``w``, on top of any of them, is a layer, ``layers.modulate``), the grid
re-centred on the agent, its cells folded into channels, the actions that would leave the
agent in place, and the actions that go the same way.

Every function is a fixed transform of the observation ``obs (..., H, W, C)`` (no parameters),
so it is tested against the environment directly (tests/test_preference_input.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.choices import check_choice
from gpbppo.envs.gathering.env import DIRECTIONS


def augment(obs: jax.Array, preference: jax.Array) -> jax.Array:
    """The thesis' state augmentation: append ``K`` constant planes holding ``w_i``.

    ``obs (..., H, W, C)``, ``preference (..., K)`` -> ``(..., H, W, C + K)``.
    """
    planes = jnp.broadcast_to(
        preference[..., None, None, :], (*obs.shape[:-1], preference.shape[-1])
    )
    return jnp.concatenate([obs, planes.astype(obs.dtype)], axis=-1)


PLANES, WEIGHTED, SCALED = "planes", "weighted", "scaled"
PREFERENCE_INPUTS = (PLANES, WEIGHTED, SCALED)


def check_preference_input(value: str, name: str = "preference_input") -> str:
    """``value`` if it is one of ``PREFERENCE_INPUTS``, else ``ValueError`` listing them."""
    return check_choice(value, PREFERENCE_INPUTS, name)


def item_values(
    obs: jax.Array, preference: jax.Array, item_channels: tuple[int, int] | None
) -> jax.Array:
    """One plane ``(..., H, W, 1)``: the scalarised value ``sum_k w_k items_k`` of the item in
    each cell, from the item planes ``obs[..., first:stop]`` (one per objective).

    Why: at preference ``w`` the scalarised task depends on the items only through these
    values (collecting an item of objective ``k`` yields ``e_k``, worth ``w_k``), so the plane
    shows the policy directly what each cell is worth, which the constant planes leave the
    convolutions to compute by multiplying two inputs (something ReLU layers do poorly)."""
    if item_channels is None:
        raise ValueError('preference_input "weighted" needs the observation\'s item planes')
    first, stop = item_channels
    items = obs[..., first:stop]
    weights = preference[..., None, None, :].astype(items.dtype)
    return (items * weights).sum(-1, keepdims=True)


def scale_items(
    obs: jax.Array, preference: jax.Array, item_channels: tuple[int, int] | None
) -> jax.Array:
    """``obs (..., H, W, C)`` with each item plane ``obs[..., first + k]`` multiplied by ``w_k``
    (``preference (..., K)``); the other planes unchanged.

    Why: on the gathering grids an item never blocks a route (a collect steps into its cell),
    so at ``w`` the scalarised task sees the items only through their values ``w_k``; the raw
    planes also show every item as worth collecting, a "collect what is near" shortcut that a
    policy learns first (docs/results/ablation: at [1, 0] the policy collects about four of
    the six worthless items). Scaled, an objective of weight 0 is not seen at all, and at any
    other ``w`` each plane still tells its objective apart for the vector critic."""
    if item_channels is None:
        raise ValueError('preference_input "scaled" needs the observation\'s item planes')
    first, stop = item_channels
    weights = preference[..., None, None, :].astype(obs.dtype)
    return jnp.concatenate(
        [obs[..., :first], obs[..., first:stop] * weights, obs[..., stop:]], axis=-1
    )


def egocentric_view(obs: jax.Array, agent_channel: int | None) -> jax.Array:
    """The grid re-centred on the agent: ``obs (..., H, W, C)`` -> ``(..., 2H - 1, 2W - 1, C)``
    with the agent's cell at the centre ``(H - 1, W - 1)`` and every cell of the grid at its
    offset from the agent; cells beyond the border are 0 in every plane (so their "free"
    plane reads as a wall). The agent's cell is the one-hot plane ``obs[..., agent_channel]``.

    Why: seen as it is, the grid makes the policy learn "an item up and to the left" once per
    agent position (the dense layer after the convolutions ties each feature to a cell); seen
    from the agent it is one pattern, wherever the agent stands. Every cell stays in view.
    """
    if agent_channel is None:
        raise ValueError("egocentric needs the observation's agent plane (a gathering grid)")
    return recentre(obs, obs[..., agent_channel])


def _agent_shifts(agent: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """The one-hot shift matrices of ``recentre``: ``rows (..., 2H - 1, H)``, ``cols (..., 2W
    - 1, W)``; ``rows[b, i, h]`` is 1 where row ``h`` of the grid lands on row ``i`` of the
    view for example ``b`` (the agent's one-hot plane ``agent (..., H, W)``)."""
    height, width = agent.shape[-2:]

    def shifts(n: int) -> np.ndarray:
        """``(n, 2n - 1, n)``: ``[p, i, h] = 1`` iff grid index ``h`` is view index ``i`` when
        the agent stands at ``p`` (``h = i + p - (n - 1)``)."""
        p, i, h = np.ogrid[:n, : 2 * n - 1, :n]
        return (h == i + p - (n - 1)).astype(np.float32)

    rows = jnp.einsum("...p,pih->...ih", agent.sum(-1).astype(dtype), shifts(height).astype(dtype))
    cols = jnp.einsum("...q,qjw->...jw", agent.sum(-2).astype(dtype), shifts(width).astype(dtype))
    return rows, cols


def recentre(x: jax.Array, agent: jax.Array) -> jax.Array:
    """Any planes over the grid ``x (..., H, W, C)`` re-centred on the agent (``agent (..., H,
    W)``, its one-hot plane): ``(..., 2H - 1, 2W - 1, C)``, 0 beyond the border
    (``egocentric_view`` of an observation).

    The shift is two contractions with one-hot shift matrices, no gather."""
    rows, cols = _agent_shifts(agent, x.dtype)
    return jnp.einsum("...ih,...hwc,...jw->...ijc", rows, x, cols)


def uncentre(view: jax.Array, agent: jax.Array) -> jax.Array:
    """The inverse of ``recentre``: the grid's own cells ``(..., H, W, C)`` read back out of a
    re-centred ``view (..., 2H - 1, 2W - 1, C)`` (the cells beyond the border dropped)."""
    rows, cols = _agent_shifts(agent, view.dtype)
    return jnp.einsum("...ih,...ijc,...jw->...hwc", rows, view, cols)


def space_to_depth(x: jax.Array, block: int) -> jax.Array:
    """Fold each ``block x block`` patch of cells into the channels: ``x (..., H, W, C)`` ->
    ``(..., ceil(H / b), ceil(W / b), b * b * C)``, the grid first padded with zero cells at
    its bottom and right to a multiple of ``b`` (TensorFlow's ``space_to_depth`` layout:
    channel ``(dy * b + dx) * C + c`` holds cell ``(b i + dy, b j + dx)``'s plane ``c``).

    Why: a lossless rearrangement (every cell's every plane is still an input) that divides
    the cells the trunk convolves by ``b * b``; the egocentric view's ``(2H - 1, 2W - 1)`` grid
    makes training 3.5x slower than the grid as it is (``benchmarks/preset_throughput.py``),
    and at ``b = 2`` it is back to about the grid's own size (2.1-2.7x faster than unfolded; it
    learns about a point less at equal steps, docs/results/ablation). ``block = 1``: ``x``
    unchanged."""
    if block < 1:
        raise ValueError(f"space_to_depth's block must be >= 1, got {block}")
    if block == 1:
        return x
    height, width, channels = x.shape[-3:]
    pad_h, pad_w = -height % block, -width % block
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 3) + [(0, pad_h), (0, pad_w), (0, 0)])
    rows, cols = (height + pad_h) // block, (width + pad_w) // block
    x = x.reshape(*x.shape[:-3], rows, block, cols, block, channels)
    x = jnp.moveaxis(x, -4, -3)  # (..., rows, cols, dy, dx, C)
    return x.reshape(*x.shape[:-3], block * block * channels)


def no_op_actions(
    obs: jax.Array, free_channel: int | None, agent_channel: int | None, item_channels
) -> jax.Array:
    """Which of the gathering grids' 8 actions would leave the agent where it is: ``obs (...,
    H, W, C)`` -> ``(..., 8)`` bool. Moves 0-3 (up, down, left, right) go nowhere into a wall,
    the border or an item; collects 4-7 towards the same directions go nowhere unless an item
    is there (``GatheringEnv.step``). So in each direction exactly one of the two moves the
    agent, or neither (a wall or the border).

    Each neighbour of the agent's cell is read as ``sum_{h, w} agent[h, w] x[h + dr, w + dc]``
    over the planes padded by one cell of zeros (beyond the border: no free cell, no item).
    """
    if free_channel is None or agent_channel is None or item_channels is None:
        raise ValueError("mask_no_ops needs the gathering grids' free, agent and item planes")
    height, width = obs.shape[-3], obs.shape[-2]
    agent = obs[..., agent_channel]
    first, stop = item_channels
    item = (obs[..., first:stop].sum(-1) > 0).astype(obs.dtype)
    free = obs[..., free_channel]
    pad = [(0, 0)] * (obs.ndim - 3) + [(1, 1), (1, 1)]
    free, item = jnp.pad(free, pad), jnp.pad(item, pad)

    def neighbour(plane: jax.Array, dr: int, dc: int) -> jax.Array:
        shifted = plane[..., 1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width]
        return (agent * shifted).sum((-2, -1)) > 0

    offsets = [(int(dr), int(dc)) for dr, dc in np.asarray(DIRECTIONS)]  # the env's own moves
    has_item = jnp.stack([neighbour(item, dr, dc) for dr, dc in offsets], -1)
    is_free = jnp.stack([neighbour(free, dr, dc) for dr, dc in offsets], -1)
    return jnp.concatenate([~is_free | has_item, ~has_item], -1)


def direction_groups(action_directions: tuple[tuple[int, int], ...]) -> np.ndarray:
    """``(A,)`` int: the logit each action reads when the actions that go the same way share
    one (``ActorCritic.direction_logits``), numbered in order of first appearance; an action
    without a direction, ``(0, 0)``, keeps a logit of its own. The gathering grids' 8 actions
    (moves 0-3, collects 4-7 towards the same directions) give ``[0, 1, 2, 3, 0, 1, 2, 3]``.

    Why: with ``mask_no_ops`` exactly one of a direction's move and collect moves the agent
    (the collect where an item is, the move elsewhere), so the pair needs one logit. With two,
    the mask shows the policy which neighbours hold an item even where its input hides them
    (``preference_input`` "scaled" at a weight of 0), and a policy whose collect logits run
    higher than its move logits walks into items worth nothing that it cannot see."""
    groups: dict[tuple, int] = {}
    index = []
    for i, (drow, dcol) in enumerate(action_directions):
        key = (int(drow), int(dcol)) if (drow, dcol) != (0, 0) else ("own", i)
        index.append(groups.setdefault(key, len(groups)))
    return np.asarray(index, np.int32)


def mask_logits(logits: jax.Array, masked: jax.Array) -> jax.Array:
    """``logits (..., A)`` with the ``masked (..., A)`` actions at a large negative value, so
    their probability is exactly 0 in float32 (a finite value, not -inf: the entropy's
    ``p log p`` stays 0 rather than NaN). Where every action is masked (an agent walled in on
    all four sides) the logits are left as they are."""
    masked = masked & ~masked.all(-1, keepdims=True)
    return jnp.where(masked, jnp.asarray(-1e9, logits.dtype), logits)
