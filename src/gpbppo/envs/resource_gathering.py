"""Resource Gathering (Barrett & Narayanan 2008) in pure JAX.

The dynamics of MO-Gymnasium's ``resource-gathering-v0``, as a functional environment: a 5 x 5
grid with gold at (0, 2), a gem at (1, 4), enemies at (0, 3) and (1, 2), and home at (4, 2),
where the agent starts. Actions 0-3 move up/down/left/right (a move off the grid leaves the
agent in place). Entering the gold or gem cell picks it up; an enemy cell kills the agent with
probability 0.1 (reward ``[-1, 0, 0]``, episode over); standing on home ends the episode with
reward ``[0, gold, gem]`` (also when a blocked move keeps the agent there). Truncation after
``max_steps`` (100, MO-Gymnasium's time limit).

Observation ``[row, column, has_gold, has_gem]`` float32. ``transition`` takes the uniform draw
that decides an enemy encounter explicitly, so that tests can replay another implementation's
random numbers; ``step`` draws it from its key.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.functional import AutoReset
from gpbppo.struct import pytree_dataclass

GOLD, GEM, HOME = (0, 2), (1, 4), (4, 2)
ENEMIES = ((0, 3), (1, 2))
KILL_PROBABILITY = 0.1
DIRECTIONS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], np.int32)


@pytree_dataclass
class RGParams:
    """``max_steps`` and ``kill_probability`` of an enemy cell."""

    max_steps: jax.Array
    kill_probability: jax.Array


@pytree_dataclass
class RGState:
    """``position (2,)`` int32, ``gold`` and ``gem`` flags (int32), ``time`` int32."""

    position: jax.Array
    gold: jax.Array
    gem: jax.Array
    time: jax.Array


def _at(position: jax.Array, cell: tuple[int, int]) -> jax.Array:
    return (position[0] == cell[0]) & (position[1] == cell[1])


@dataclass(frozen=True)
class ResourceGathering(AutoReset):
    """The functional environment: ``reset(key, params)``, ``step(key, state, action, params)``."""

    size: int = 5
    num_actions: int = 4
    num_objectives: int = 3
    observation_shape: tuple[int, ...] = (4,)
    # MO-Gymnasium's observation-space bounds (the network scales observations by them)
    observation_low: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    observation_high: tuple[float, ...] = (5.0, 5.0, 5.0, 5.0)

    def default_params(self) -> RGParams:
        return RGParams(jnp.asarray(100, jnp.int32), jnp.asarray(KILL_PROBABILITY, jnp.float32))

    @staticmethod
    def observe(state: RGState) -> jax.Array:
        return jnp.concatenate([state.position, jnp.stack([state.gold, state.gem])]).astype(
            jnp.float32
        )

    def reset(self, key: jax.Array, params: RGParams) -> tuple[jax.Array, RGState]:
        del key  # the agent always starts at home without resources
        zero = jnp.zeros((), jnp.int32)
        state = RGState(jnp.asarray(HOME, jnp.int32), zero, zero, zero)
        return self.observe(state), state

    def transition(
        self, state: RGState, action: jax.Array, draw: jax.Array, params: RGParams
    ) -> tuple[jax.Array, RGState, jax.Array, jax.Array, jax.Array]:
        """One step with ``draw ~ U[0, 1)`` deciding an enemy encounter.

        Returns ``(obs (4,), state, reward (3,), terminated, truncated)``."""
        target = state.position + jnp.asarray(DIRECTIONS)[action]
        inside = (target >= 0).all() & (target < self.size).all()
        position = jnp.where(inside, target, state.position).astype(jnp.int32)
        gold = jnp.maximum(state.gold, _at(position, GOLD).astype(jnp.int32))
        gem = jnp.maximum(state.gem, _at(position, GEM).astype(jnp.int32))
        enemy = _at(position, ENEMIES[0]) | _at(position, ENEMIES[1])
        killed = enemy & (draw < params.kill_probability)
        home = _at(position, HOME)
        reward = jnp.stack(
            [
                jnp.where(killed, -1.0, 0.0),
                jnp.where(home, gold, 0).astype(jnp.float32),
                jnp.where(home, gem, 0).astype(jnp.float32),
            ]
        )
        time = state.time + 1
        new = RGState(position, gold, gem, time)
        return self.observe(new), new, reward, killed | home, time >= params.max_steps

    def step(
        self, key: jax.Array, state: RGState, action: jax.Array, params: RGParams
    ) -> tuple[jax.Array, RGState, jax.Array, jax.Array, jax.Array]:
        return self.transition(state, action, jax.random.uniform(key), params)
