"""The gathering dynamics in NumPy: a batched twin of the JAX environment and one fast env.

Both follow ``GatheringEnv.step`` / ``step_autoreset`` (``gathering/env.py``, docs/spec.md §1)
exactly, ``observe_time`` included (the time-to-go plane, the horizon terminal); only the
random stream of the resets differs (the same distribution: a uniformly random ordered subset
of ``1 + K n`` free cells). Tested step for step against the JAX environment on random layouts
with walls (``tests/envs/test_numpy_env.py``). No JAX is imported, so the Gymnasium face
(``gym_env``) built on ``GatheringStepper`` starts fast, pickles and runs in forked or spawned
vector-env workers.

``NumpyGathering``: ``N`` environments stepped together with array operations (no loop over
envs), for the PyTorch peer (``benchmarks/peers``). Observation ``(N, H, W, C)`` float32
layers ``[free, agent, items of objective 1..K]`` (+ the time to go with ``observe_time``);
actions ``(N,)`` ints in 0..7; reward ``(N, K)`` float32. State (settable, for tests against
the JAX env): ``agent_pos (N, 2)`` int32 (row, col), ``items (N, H, W)`` int32 (0 empty, else
objective + 1), ``time (N,)`` int32.

``GatheringStepper``: one environment in plain Python on an observation kept up to date in
place (a step changes at most three cells), about 100x faster per step than one JAX dispatch.

Either takes what ``variants.resolve_variant`` takes: a preset id or alias, a registered
variant's name, a variant file, a ``GatheringSpec``, ``Variant`` or dict; ``overrides``
replace spec fields (``walls=(...)``, ``max_steps=30``).
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from gpbppo.envs.gathering.layouts import GatheringSpec
from gpbppo.envs.gathering.variants import resolve_variant, validate_spec

NUM_ACTIONS = 8
# (row, col) offsets of up, down, left, right: the same order as the JAX env
DIRECTIONS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)
_DIRECTIONS = tuple((int(dr), int(dc)) for dr, dc in DIRECTIONS)


def build_spec(env, **overrides) -> GatheringSpec:
    """The validated ``GatheringSpec`` of ``env`` with ``overrides`` applied."""
    spec = resolve_variant(env).spec
    if overrides:
        unknown = sorted(set(overrides) - {f.name for f in fields(GatheringSpec)})
        if unknown:
            raise ValueError(
                f"unknown GatheringSpec field(s) {', '.join(unknown)} (region preferences are "
                "scenario data, not the environment's)"
            )
        spec = replace(spec, **overrides)
    validate_spec(spec)
    return spec


def time_to_go(time, horizon: int) -> np.ndarray:
    """``max(T - t, 0) / T`` as float32, bit for bit as the JAX env's: XLA divides by the
    constant ``T`` as a multiplication by its float32 reciprocal (1 ulp off a true division
    for most ``T``)."""
    steps_left = np.maximum(horizon - np.asarray(time), 0).astype(np.float32)
    return steps_left * (np.float32(1) / np.float32(horizon))


class _Geometry:
    """What both steppers know of ``env_id``'s grid before any state: its validated spec, sizes,
    horizon, walls and regions, and the observation's shape ``(H, W, C)``."""

    def __init__(self, env_id, **overrides):
        spec = build_spec(env_id, **overrides)
        self.env_id = env_id
        self.spec = spec
        self.height, self.width = spec.height, spec.width
        self.num_objectives = spec.num_objectives
        self.items_per_objective = spec.items_per_objective
        self.num_actions = NUM_ACTIONS
        self.max_steps = spec.max_steps
        # T of the time-to-go plane (GatheringEnv.time_horizon), or None
        self.time_horizon = spec.max_steps if spec.observe_time else None
        channels = 2 + self.num_objectives + (self.time_horizon is not None)
        self.observation_shape = (self.height, self.width, channels)
        self.walls, self.region_map = validate_spec(spec)


class NumpyGathering(_Geometry):
    """``num_envs`` gathering environments of ``env_id`` stepped together (see the module)."""

    def __init__(self, env_id="gather-2obj", num_envs: int = 1, seed: int = 0, **overrides):
        super().__init__(env_id, **overrides)
        self.num_envs = int(num_envs)
        self._free = (~self.walls).astype(np.float32)
        self._free_flat = ~self.walls.reshape(-1)
        self._kinds = np.arange(1, self.num_objectives + 1, dtype=np.int32)
        self._types = np.repeat(self._kinds, self.items_per_objective)  # (K n,)
        self._rows = np.arange(self.num_envs)
        self.rng = np.random.default_rng(seed)
        n = self.num_envs
        self.agent_pos = np.zeros((n, 2), np.int32)
        self.items = np.zeros((n, self.height, self.width), np.int32)
        self.time = np.zeros((n,), np.int32)

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of ``agent_pos (N, 2)``, ``items (N, H, W)``, ``time (N,)``."""
        return {
            "agent_pos": self.agent_pos.copy(),
            "items": self.items.copy(),
            "time": self.time.copy(),
        }

    def set_state(self, agent_pos, items, time) -> np.ndarray:
        """Replace the state of every env; returns the matching observation."""
        n, h, w = self.num_envs, self.height, self.width
        self.agent_pos = np.asarray(agent_pos, np.int32).reshape(n, 2).copy()
        self.items = np.asarray(items, np.int32).reshape(n, h, w).copy()
        self.time = np.asarray(time, np.int32).reshape(n).copy()
        return self.observe()

    # ------------------------------------------------------------ observation
    def observe(self) -> np.ndarray:
        """``(N, H, W, C)`` float32: free cells, agent, one layer per objective's items, and
        with ``observe_time`` the time to go."""
        k = self.num_objectives
        obs = np.empty((self.num_envs, *self.observation_shape), np.float32)
        obs[..., 0] = self._free
        obs[..., 1] = 0.0
        obs[self._rows, self.agent_pos[:, 0], self.agent_pos[:, 1], 1] = 1.0
        obs[..., 2 : 2 + k] = self.items[..., None] == self._kinds
        if self.time_horizon is not None:
            obs[..., -1] = time_to_go(self.time, self.time_horizon)[:, None, None]
        return obs

    # ------------------------------------------------------------------ reset
    def _reset_envs(self, index: np.ndarray) -> None:
        """Place agent and items uniformly on distinct free cells, for envs ``index``."""
        m = len(index)
        if m == 0:
            return
        cells = self.height * self.width
        scores = self.rng.random((m, cells))
        scores[:, ~self._free_flat] = -1.0  # walls rank last
        chosen = np.argsort(-scores, axis=1, kind="stable")[:, : 1 + len(self._types)]
        items = np.zeros((m, cells), np.int32)
        items[np.arange(m)[:, None], chosen[:, 1:]] = self._types
        self.items[index] = items.reshape(m, self.height, self.width)
        agent = chosen[:, 0]
        self.agent_pos[index] = np.stack([agent // self.width, agent % self.width], 1)
        self.time[index] = 0

    def reset(self) -> np.ndarray:
        """Reset every env; returns ``obs (N, H, W, C)``."""
        self._reset_envs(self._rows)
        return self.observe()

    # ------------------------------------------------------------------- step
    def step_no_reset(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One transition of every env, without auto-reset (``GatheringEnv.step``).

        Returns ``(obs, reward (N, K), terminated (N,), truncated (N,))``.
        """
        actions = np.asarray(actions, np.int64).reshape(self.num_envs)
        target = self.agent_pos + DIRECTIONS[actions % 4]
        r, c = target[:, 0], target[:, 1]
        inside = (r >= 0) & (r < self.height) & (c >= 0) & (c < self.width)
        row = np.clip(r, 0, self.height - 1)
        col = np.clip(c, 0, self.width - 1)
        item = np.where(inside, self.items[self._rows, row, col], 0)  # 0 or objective + 1
        wall = np.where(inside, self.walls[row, col], True)
        is_collect = actions >= 4
        moves = np.where(is_collect, item > 0, inside & ~wall & (item == 0))
        collected = is_collect & (item > 0)

        self.agent_pos = np.where(moves[:, None], target, self.agent_pos).astype(np.int32)
        self.items[self._rows[collected], row[collected], col[collected]] = 0
        reward = (collected[:, None] & (self._kinds == item[:, None])).astype(np.float32)
        self.time = self.time + 1
        at_limit = self.time >= self.max_steps
        # time observed: the limit is a terminal state; else a truncation to bootstrap through
        none = np.zeros((self.num_envs,), bool)
        terminated, truncated = (
            (at_limit, none) if self.time_horizon is not None else (none, at_limit)
        )
        return self.observe(), reward, terminated, truncated

    def step(self, actions):
        """``step_no_reset``, then reset where the episode ended (``step_autoreset``).

        Returns ``(obs, reward (N, K), terminated (N,), truncated (N,), final_obs)``: ``obs``
        already belongs to the next episode where one ended; ``final_obs`` is the observation
        the transition reached (what a truncated episode's value bootstraps from).
        """
        final_obs, reward, terminated, truncated = self.step_no_reset(actions)
        done = terminated | truncated
        if done.any():
            self._reset_envs(np.flatnonzero(done))
            obs = np.where(done[:, None, None, None], self.observe(), final_obs)
        else:
            obs = final_obs
        return obs, reward, terminated, truncated, final_obs


class GatheringStepper(_Geometry):
    """One gathering environment stepped in plain Python (see the module).

    ``obs`` is the live ``(H, W, C)`` float32 observation, updated in place by ``reset``,
    ``set_state`` and ``step`` (which return it): copy it to keep it. State: ``row``, ``col``
    (the agent's cell), ``time``; ``get_state`` gives arrays as ``NumpyGathering``'s.
    """

    def __init__(self, env_id="gather-2obj", **overrides):
        super().__init__(env_id, **overrides)
        self._walls = self.walls.tolist()  # Python lists: scalar reads ~5x faster than NumPy's
        self._free_cells = np.flatnonzero(~self.walls.reshape(-1))
        self._kinds = np.arange(1, self.num_objectives + 1, dtype=np.int32)
        self._types = np.repeat(self._kinds, self.items_per_objective)  # (K n,)
        self.obs = np.zeros(self.observation_shape, np.float32)
        self.obs[..., 0] = ~self.walls
        self._items = [[0] * self.width for _ in range(self.height)]
        self.row = self.col = self.time = 0

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Place the agent and all items on distinct free cells drawn with ``rng``."""
        chosen = rng.choice(self._free_cells, 1 + len(self._types), replace=False)
        items = np.zeros(self.height * self.width, np.int32)
        items[chosen[1:]] = self._types
        agent = int(chosen[0])
        return self.set_state((agent // self.width, agent % self.width), items, 0)

    def set_state(self, agent_pos, items, time) -> np.ndarray:
        """Replace the state (agent ``(row, col)``, ``items (H, W)``, ``time``); returns ``obs``."""
        items = np.asarray(items, np.int32).reshape(self.height, self.width)
        self._items = items.tolist()
        self.row, self.col = (int(v) for v in agent_pos)
        self.time = int(time)
        obs = self.obs
        obs[..., 1:] = 0.0
        obs[self.row, self.col, 1] = 1.0
        obs[..., 2 : 2 + self.num_objectives] = items[..., None] == self._kinds
        if self.time_horizon is not None:
            obs[..., -1] = time_to_go(self.time, self.time_horizon)
        return obs

    def get_state(self) -> dict[str, np.ndarray]:
        """``agent_pos (2,)`` int32, ``items (H, W)`` int32, ``time ()`` int32 (copies)."""
        return {
            "agent_pos": np.array([self.row, self.col], np.int32),
            "items": np.array(self._items, np.int32),
            "time": np.int32(self.time),
        }

    def step(self, action: int) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        """One transition (``GatheringEnv.step``) for ``action`` an ``int`` in 0..7 (the caller
        checks it); returns ``(obs, reward (K,) float32, terminated, truncated)``."""
        drow, dcol = _DIRECTIONS[action & 3]
        row, col = self.row + drow, self.col + dcol
        reward = np.zeros(self.num_objectives, np.float32)
        obs = self.obs
        if 0 <= row < self.height and 0 <= col < self.width:
            item = self._items[row][col]  # 0 or objective + 1
            # a collect enters an item's cell; a move enters a free cell without an item
            enters = item > 0 if action >= 4 else not item and not self._walls[row][col]
            if enters:
                if item:  # only a collect enters an item's cell
                    self._items[row][col] = 0
                    obs[row, col, 1 + item] = 0.0
                    reward[item - 1] = 1.0
                obs[self.row, self.col, 1] = 0.0
                obs[row, col, 1] = 1.0
                self.row, self.col = row, col
        self.time += 1
        at_limit = self.time >= self.max_steps
        if self.time_horizon is None:
            return obs, reward, False, at_limit
        # time observed: the limit is a terminal state (as GatheringEnv with time_horizon)
        obs[..., -1] = time_to_go(self.time, self.time_horizon)
        return obs, reward, at_limit, False
