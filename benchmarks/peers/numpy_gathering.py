"""A vectorised NumPy twin of ``gpbppo``'s gathering environment, for the PyTorch peer.

Dynamics are identical to ``GatheringEnv.step`` / ``step_autoreset``
(``src/gpbppo/envs/gathering/env.py``); only the random stream of the resets differs.
Everything is batched over ``N`` environments with array operations (no loop over envs).

Observation: ``(N, H, W, 2 + K)`` float32 layers ``[free, agent, items of objective 1..K]``.
Actions: ``(N,)`` ints in 0..7; 0-3 move up/down/left/right, 4-7 collect up/down/left/right.
Reward: ``(N, K)`` float32. Never terminates; truncates after ``max_steps`` steps, then resets
that env (``final_obs`` keeps the observation reached before the reset).

State (settable, for tests against the JAX env): ``agent_pos (N, 2)`` int32 (row, col),
``items (N, H, W)`` int32 (0 empty, else objective + 1), ``time (N,)`` int32.

``gpbppo`` is imported only to read the layout of an environment id (walls, sizes, horizon).
"""

from __future__ import annotations

import numpy as np

import gpbppo

NUM_ACTIONS = 8
# (row, col) offsets of up, down, left, right: the same order as the JAX env
DIRECTIONS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)


class NumpyGathering:
    """``num_envs`` gathering environments of ``env_id`` stepped together.

    ``overrides`` are passed to ``gpbppo.make`` (e.g. ``walls=(...)``, ``max_steps=30``).
    """

    def __init__(self, env_id: str, num_envs: int, seed: int = 0, **overrides):
        env, params = gpbppo.make(env_id, **overrides)
        self.env_id = env_id
        self.num_envs = int(num_envs)
        self.height, self.width = env.height, env.width
        self.num_objectives = env.num_objectives
        self.items_per_objective = env.items_per_objective
        self.num_actions = NUM_ACTIONS
        self.max_steps = int(params.max_steps)
        self.observation_shape = (self.height, self.width, 2 + self.num_objectives)
        self.walls = np.asarray(params.walls, dtype=bool)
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
        """``(N, H, W, 2 + K)`` float32: free cells, agent, one layer per objective's items."""
        n, h, w = self.num_envs, self.height, self.width
        obs = np.empty((n, h, w, 2 + self.num_objectives), np.float32)
        obs[..., 0] = self._free
        obs[..., 1] = 0.0
        obs[self._rows, self.agent_pos[:, 0], self.agent_pos[:, 1], 1] = 1.0
        obs[..., 2:] = self.items[..., None] == self._kinds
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
        """Reset every env; returns ``obs (N, H, W, 2 + K)``."""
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
        terminated = np.zeros((self.num_envs,), bool)
        truncated = self.time >= self.max_steps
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
