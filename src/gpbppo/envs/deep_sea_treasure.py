"""Deep Sea Treasure (Vamplew et al. 2011; the convex map of Yang et al. 2019) in pure JAX.

The dynamics of MO-Gymnasium's ``deep-sea-treasure-v0``, as a functional environment that can
be jitted and vmapped: an 11 x 11 grid whose seabed cells (-10) cannot be entered; the
submarine starts at (0, 0); actions 0-3 move up/down/left/right (a move off the grid or into
the seabed leaves it in place). Reward ``[treasure, -1]``: the treasure's value when the
submarine stands on a treasure cell, which ends the episode, and -1 for time on every step.
Truncation after ``max_steps`` (100, the time limit MO-Gymnasium registers; like its
``TimeLimit``, a step can be both terminal and truncated).

Observation: the submarine's ``(row, column)`` as float32 (MO-Gymnasium's is int32; the values
are the same).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.functional import AutoReset
from gpbppo.struct import pytree_dataclass

SEABED = -10.0
# values of the treasures along the seabed, and the seabed itself (-10), by row
CONVEX_MAP = np.zeros((11, 11), np.float32)
_TREASURES = {
    (1, 0): 0.7,
    (2, 1): 8.2,
    (3, 2): 11.5,
    (4, 3): 14.0,
    (4, 4): 15.1,
    (4, 5): 16.1,
    (7, 6): 19.6,
    (7, 7): 20.3,
    (9, 8): 22.4,
    (10, 9): 23.7,
}
for (_row, _col), _value in _TREASURES.items():
    CONVEX_MAP[_row, _col] = _value
    CONVEX_MAP[_row + 1 :, _col] = SEABED  # everything below a treasure is seabed
DIRECTIONS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], np.int32)


@pytree_dataclass
class DSTParams:
    """``sea_map (11, 11)`` float32 (0 water, -10 seabed, > 0 treasure); ``max_steps``."""

    sea_map: jax.Array
    max_steps: jax.Array


@pytree_dataclass
class DSTState:
    """``position (2,)`` int32 (row, column); ``time`` int32."""

    position: jax.Array
    time: jax.Array


@dataclass(frozen=True)
class DeepSeaTreasure(AutoReset):
    """The functional environment: ``reset(key, params)``, ``step(key, state, action, params)``."""

    num_actions: int = 4
    num_objectives: int = 2
    observation_shape: tuple[int, ...] = (2,)
    # MO-Gymnasium's observation-space bounds (the network scales observations by them)
    observation_low: tuple[float, ...] = (0.0, 0.0)
    observation_high: tuple[float, ...] = (11.0, 11.0)

    def default_params(self) -> DSTParams:
        return DSTParams(jnp.asarray(CONVEX_MAP), jnp.asarray(100, jnp.int32))

    @staticmethod
    def observe(state: DSTState) -> jax.Array:
        return state.position.astype(jnp.float32)

    def reset(self, key: jax.Array, params: DSTParams) -> tuple[jax.Array, DSTState]:
        del key  # the start is always (0, 0)
        state = DSTState(jnp.zeros((2,), jnp.int32), jnp.zeros((), jnp.int32))
        return self.observe(state), state

    def step(
        self, key: jax.Array, state: DSTState, action: jax.Array, params: DSTParams
    ) -> tuple[jax.Array, DSTState, jax.Array, jax.Array, jax.Array]:
        """Returns ``(obs (2,), state, reward (2,), terminated, truncated)``."""
        del key
        height, width = params.sea_map.shape
        target = state.position + jnp.asarray(DIRECTIONS)[action]
        inside = (target >= 0).all() & (target[0] < height) & (target[1] < width)
        cell = params.sea_map[jnp.clip(target[0], 0, height - 1), jnp.clip(target[1], 0, width - 1)]
        position = jnp.where(inside & (cell != SEABED), target, state.position)
        value = params.sea_map[position[0], position[1]]
        terminated = value > 0
        reward = jnp.stack([jnp.where(terminated, value, 0.0), jnp.asarray(-1.0)])
        time = state.time + 1
        new = DSTState(position.astype(jnp.int32), time)
        return self.observe(new), new, reward, terminated, time >= params.max_steps
