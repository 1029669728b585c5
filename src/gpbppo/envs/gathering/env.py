"""Multi-objective item gathering (docs/spec.md §1): pure-JAX dynamics, vector rewards.

Observation: ``(H, W, 2 + K)`` float32 layers ``[free, agent, items of objective 1..K]``; with
    ``time_horizon`` set, one more constant plane holding the time to go ``(T - t) / T``.
    The thesis' preference planes are appended by the network (``networks.augment``), so one
    observation can be paired with any preference (needed when the preference shifts).
Actions: 8 discrete; 0-3 move up/down/left/right, 4-7 collect up/down/left/right.
    A move into a wall, the border or an item leaves the agent in place. A collect towards an
    adjacent item of objective ``k`` steps into that cell, removes the item, and yields ``e_k``.
Reward: ``(K,)`` float32 vector; never scalarised here.
Termination: never, and truncation after ``params.max_steps`` steps (bootstrap the value): the
    thesis' setting, in which time is not observed. With ``time_horizon`` the time is part of the
    observation, so the horizon is a true terminal state instead: the episode *terminates* after
    ``params.max_steps`` steps (Pardo et al., 2018, "Time Limits in Reinforcement Learning").
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from gpbppo.envs.functional import AutoReset
from gpbppo.envs.gathering.types import EnvParams, EnvState

NUM_ACTIONS = 8
# (row, col) offsets of up, down, left, right
DIRECTIONS = jnp.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=jnp.int32)
ACTION_NAMES = (
    "up",
    "down",
    "left",
    "right",
    "collect-up",
    "collect-down",
    "collect-left",
    "collect-right",
)


def top_indices(scores: jax.Array, k: int) -> jax.Array:
    """Indices ``(k,)`` of the ``k`` largest of ``scores (n,)``, largest first.

    Equal to ``lax.top_k(scores, k)[1]`` for distinct scores, computed by ``k`` argmax passes:
    XLA:CPU sorts a batch one row at a time, and under ``vmap`` over thousands of envs that
    sort cost ~50x the rest of the step.
    """
    positions = jnp.arange(scores.shape[-1])

    def pick(i, carry):
        remaining, chosen = carry
        best = jnp.argmax(remaining).astype(jnp.int32)
        remaining = jnp.where(positions == best, -jnp.inf, remaining)
        return remaining, chosen.at[i].set(best)

    _, chosen = jax.lax.fori_loop(0, k, pick, (scores, jnp.zeros((k,), jnp.int32)), unroll=True)
    return chosen


@dataclass(frozen=True)
class GatheringEnv(AutoReset):
    """Static structure of a gathering environment (fixes every array shape).

    Attributes:
        height, width: grid size ``H x W``.
        num_objectives: ``K``, one item type per objective.
        items_per_objective: ``n`` items of each type placed at reset.
        time_horizon: ``T`` of the time-to-go plane, or None (the thesis) for no time plane.
            Static rather than read from ``params.max_steps``: evaluation lifts that limit
            (``evaluation.episodes.without_truncation``) and must still show the time to go
            the policy was trained with.
    """

    height: int
    width: int
    num_objectives: int
    items_per_objective: int
    time_horizon: int | None = None

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    @property
    def observation_shape(self) -> tuple[int, int, int]:
        return (self.height, self.width, 2 + self.num_objectives + self.observes_time)

    @property
    def action_directions(self) -> tuple[tuple[int, int], ...]:
        """``(drow, dcol)`` of each action: a move and a collect towards the same side share
        one (how the grid's symmetries map actions, ``networks.symmetry``)."""
        steps = tuple((int(r), int(c)) for r, c in DIRECTIONS.tolist())
        return steps + steps

    @property
    def free_channel(self) -> int:
        """The observation's free plane (1 where there is no wall)."""
        return 0

    @property
    def agent_channel(self) -> int:
        """The observation's agent plane (one-hot)."""
        return 1

    @property
    def item_channels(self) -> tuple[int, int]:
        """``(first, stop)``: the observation's item planes, one per objective."""
        return (2, 2 + self.num_objectives)

    @property
    def observes_time(self) -> bool:
        return self.time_horizon is not None

    @property
    def num_items(self) -> int:
        return self.num_objectives * self.items_per_objective

    # ------------------------------------------------------------------ reset
    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Place the agent and all items uniformly on distinct free cells.

        Placement ranks one uniform draw per cell (walls ranked last) and takes the top
        ``1 + K n`` cells: a uniformly random subset, cheap enough to run every step under vmap.
        """
        cells = self.height * self.width
        scores = jax.random.uniform(key, (cells,))
        scores = jnp.where(params.walls.reshape(-1), -1.0, scores)
        chosen = top_indices(scores, 1 + self.num_items)  # (1 + K n,)
        types = jnp.repeat(
            jnp.arange(1, self.num_objectives + 1, dtype=jnp.int32), self.items_per_objective
        )
        items = jnp.zeros((cells,), jnp.int32).at[chosen[1:]].set(types)
        agent = chosen[0]
        state = EnvState(
            agent_pos=jnp.stack([agent // self.width, agent % self.width]).astype(jnp.int32),
            items=items.reshape(self.height, self.width),
            time=jnp.zeros((), jnp.int32),
        )
        return self.observe(state, params), state

    # ------------------------------------------------------------------- step
    def step(
        self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array]:
        """One transition without auto-reset.

        Returns ``(obs (H, W, C), state, reward (K,), terminated (), truncated ())``.
        ``key`` is unused (the dynamics are deterministic) and kept for the functional contract.
        """
        del key
        action = jnp.asarray(action, jnp.int32)
        target = state.agent_pos + DIRECTIONS[action % 4]
        inside = (
            (target[0] >= 0)
            & (target[0] < self.height)
            & (target[1] >= 0)
            & (target[1] < self.width)
        )
        row = jnp.clip(target[0], 0, self.height - 1)
        col = jnp.clip(target[1], 0, self.width - 1)
        item = jnp.where(inside, state.items[row, col], 0)  # 0 or objective + 1
        wall = jnp.where(inside, params.walls[row, col], True)
        is_collect = action >= 4
        moves = jnp.where(is_collect, item > 0, inside & ~wall & (item == 0))
        collected = is_collect & (item > 0)

        agent_pos = jnp.where(moves, target, state.agent_pos).astype(jnp.int32)
        items = jnp.where(collected, state.items.at[row, col].set(0), state.items)
        reward = (collected & (jnp.arange(1, self.num_objectives + 1) == item)).astype(jnp.float32)
        time = state.time + 1
        new_state = EnvState(agent_pos=agent_pos, items=items, time=time)
        at_limit = time >= params.max_steps
        # time observed: the limit is a terminal state; else a truncation to bootstrap through
        terminated = at_limit if self.observes_time else jnp.zeros((), bool)
        truncated = jnp.zeros((), bool) if self.observes_time else at_limit
        return self.observe(new_state, params), new_state, reward, terminated, truncated

    # ------------------------------------------------------------ observation
    def observe(self, state: EnvState, params: EnvParams) -> jax.Array:
        """Observation layers ``(H, W, C)`` float32: free, agent, items per objective, and with
        ``time_horizon`` the time to go ``max(T - t, 0) / T`` (1 at reset, 0 at the horizon)."""
        free = (~params.walls).astype(jnp.float32)
        agent = (
            jnp.zeros((self.height, self.width), jnp.float32)
            .at[state.agent_pos[0], state.agent_pos[1]]
            .set(1.0)
        )
        kinds = jnp.arange(1, self.num_objectives + 1, dtype=jnp.int32)
        items = (state.items[..., None] == kinds).astype(jnp.float32)  # (H, W, K)
        layers = [free[..., None], agent[..., None], items]
        if self.observes_time:
            to_go = jnp.maximum(self.time_horizon - state.time, 0) / self.time_horizon
            layers.append(jnp.full((self.height, self.width, 1), to_go, jnp.float32))
        return jnp.concatenate(layers, axis=-1)

    def region_of(self, state: EnvState, params: EnvParams) -> jax.Array:
        """Region index (scalar int32) of the agent's cell."""
        return params.region_map[state.agent_pos[0], state.agent_pos[1]]
