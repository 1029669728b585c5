"""The gathering environments as Gymnasium / MO-Gymnasium environments.

``GatheringGymEnv`` runs the library's own JAX dynamics one step at a time on the host: a
vector reward ``(K,)`` with its ``reward_space``, ``render_mode`` ``"rgb_array"`` or ``"ansi"``,
and seeding through ``reset(seed=...)``. ``import gpbppo`` registers ``gpbppo/gather-2obj-v0``
and ``gpbppo/gather-3obj-v0`` with this class as their entry point (from
``gpbppo.envs.gym_registration``, which imports no JAX: this module is imported only by
``make``), so that after ``import gpbppo``, ``mo_gymnasium.make("gpbppo/gather-2obj-v0")``
works. The environment truncates itself after its horizon, so no ``TimeLimit`` is added.
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from gpbppo.envs.gathering.render import render_rgb, render_text
from gpbppo.envs.gym_registration import (  # noqa: F401  (still importable from here)
    NAMESPACE,
    gymnasium_id,
    register_gymnasium_envs,
)
from gpbppo.envs.registry import make


class GatheringGymEnv(gymnasium.Env):
    """A registered gathering variant (``env_id``) behind the Gymnasium API.

    Observation ``(H, W, 2 + K)`` float32 in ``{0, 1}``; 8 discrete actions; reward ``(K,)``
    float32 (``e_k`` when an item of objective ``k`` is collected).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(self, env_id: str = "gather-2obj", render_mode: str | None = None, **overrides):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.jax_env, self.jax_params = make(env_id, **overrides)
        self.env_id = env_id
        self.render_mode = render_mode
        k = self.jax_env.num_objectives
        self.observation_space = spaces.Box(0.0, 1.0, self.jax_env.observation_shape, np.float32)
        self.action_space = spaces.Discrete(self.jax_env.num_actions)
        self.reward_space = spaces.Box(0.0, 1.0, (k,), np.float32)
        self.reward_dim = k
        self._reset = jax.jit(self.jax_env.reset)
        self._step = jax.jit(self.jax_env.step)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        obs, self._state = self._reset(key, self.jax_params)
        return np.asarray(obs, np.float32), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        key = jax.random.PRNGKey(0)  # the dynamics are deterministic
        obs, self._state, reward, terminated, truncated = self._step(
            key, self._state, jnp.asarray(int(action), jnp.int32), self.jax_params
        )
        return (
            np.asarray(obs, np.float32),
            np.asarray(reward, np.float32),
            bool(terminated),
            bool(truncated),
            {},
        )

    def render(self):
        if self._state is None or self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            return render_text(self._state, self.jax_params)
        return render_rgb(self._state, self.jax_params)
