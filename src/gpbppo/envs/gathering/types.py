"""Data types of the item-gathering environment.

Three homes for data (as in gymnax): the static structure lives on ``GatheringEnv``
(grid size, number of objectives and items: they fix array shapes), the traced knobs live in
``EnvParams`` (walls, horizon, regions), and the dynamic state lives in ``EnvState``.
"""

from __future__ import annotations

import jax

from gpbppo.struct import pytree_dataclass


@pytree_dataclass
class EnvParams:
    """Traced parameters of a gathering environment.

    Attributes:
        walls: ``(H, W)`` bool, True where a cell is a wall (unmovable).
        max_steps: scalar int32, the horizon ``T``; the episode is truncated after ``T`` steps.
        region_map: ``(H, W)`` int32, the region index of every cell (all 0 without regions).
            What each region favours is scenario data, not the environment's: the region
            shift takes ``region_preferences (R, K)`` (``gpbppo.evaluation.scenarios``).
    """

    walls: jax.Array
    max_steps: jax.Array
    region_map: jax.Array


@pytree_dataclass
class EnvState:
    """Dynamic state of one environment.

    Attributes:
        agent_pos: ``(2,)`` int32, (row, column) of the agent.
        items: ``(H, W)`` int32, 0 for no item, ``k + 1`` for an item of objective ``k``.
        time: scalar int32, steps taken in the current episode.
    """

    agent_pos: jax.Array
    items: jax.Array
    time: jax.Array
