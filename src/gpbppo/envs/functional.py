"""What every JAX environment of the library shares: same-step auto-reset over a batch.

A functional environment has ``reset(key, params) -> (obs, state)`` and ``step(key, state,
action, params) -> (obs, state, reward (K,), terminated, truncated)``, plus ``num_actions``,
``num_objectives`` and ``observation_shape``. ``AutoReset`` adds the rollout's batched step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


class AutoReset:
    """Mixin: ``step_autoreset`` and ``step_autoreset_batch`` from ``reset`` and ``step``."""

    def step_autoreset(self, key: jax.Array, state, action: jax.Array, params):
        """``step``, then reset where the episode ended.

        Returns ``(obs, state, reward, terminated, truncated, final_obs)``: ``obs``/``state``
        already belong to the next episode where it ended; ``final_obs`` is the observation
        the transition reached (what the value must bootstrap from on truncation).
        """
        step_key, reset_key = jax.random.split(key)
        final_obs, next_state, reward, terminated, truncated = self.step(
            step_key, state, action, params
        )
        reset_obs, reset_state = self.reset(reset_key, params)
        done = terminated | truncated
        state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
        obs = jnp.where(done, reset_obs, final_obs)
        return obs, state, reward, terminated, truncated, final_obs

    def step_autoreset_batch(self, keys: jax.Array, states, actions: jax.Array, params):
        """``step_autoreset`` over a batch of envs (leading axis ``N`` on every argument but
        ``params``), with the same results as ``jax.vmap(step_autoreset)``.

        Why not that vmap: it computes a reset for every env on every step and keeps it only
        where the episode ended. Here resets are computed only on steps where some env ended
        (``lax.cond``); envs that start together and share a horizon reset once per episode.
        """
        split = jax.vmap(jax.random.split)(keys)  # (N, 2, key): as step_autoreset splits
        step_keys, reset_keys = split[:, 0], split[:, 1]
        final_obs, next_states, reward, terminated, truncated = jax.vmap(
            self.step, in_axes=(0, 0, 0, None)
        )(step_keys, states, actions, params)
        done = terminated | truncated

        def reset_done(_):
            reset_obs, reset_states = jax.vmap(self.reset, in_axes=(0, None))(reset_keys, params)
            where = lambda r, s: jnp.where(done.reshape(-1, *[1] * (s.ndim - 1)), r, s)  # noqa: E731
            return where(reset_obs, final_obs), jax.tree.map(where, reset_states, next_states)

        obs, states = jax.lax.cond(done.any(), reset_done, lambda _: (final_obs, next_states), None)
        return obs, states, reward, terminated, truncated, final_obs
