"""A trained policy reloaded for inference: ``load_policy(path).act(obs, preference, key)``."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.checkpoint import CheckpointError, latest_checkpoint, read_checkpoint, unflatten_named
from gpbppo.envs.gathering import EnvParams, GatheringEnv
from gpbppo.envs.registry import make
from gpbppo.networks import ActorCritic, init_params
from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.train import make_network
from gpbppo.preferences import validate_preference


@dataclass(frozen=True, eq=False)
class Policy:
    """A preference-conditioned policy with its environment.

    ``act``, ``logits`` and ``values`` take one observation ``(H, W, C)`` or a batch
    ``(..., H, W, C)`` with a preference ``(K,)`` (shared) or ``(..., K)``.
    """

    network: ActorCritic
    params: dict
    config: PPOConfig
    env: GatheringEnv
    env_params: EnvParams
    meta: dict

    @property
    def env_id(self) -> str:
        return self.config.env_id

    @property
    def num_objectives(self) -> int:
        return self.env.num_objectives

    def check_preference(self, preference) -> jax.Array:
        """Validate one ``(K,)`` or a batch ``(..., K)`` of preferences for this policy."""
        w = np.asarray(preference, np.float32)
        for row in w.reshape(-1, w.shape[-1]) if w.ndim > 1 else [w]:
            validate_preference(row, self.num_objectives)
        return jnp.asarray(w)

    @cached_property
    def _forward(self):
        return jax.jit(self.network.apply)

    def _batched(self, obs, preference):
        obs = jnp.asarray(obs, jnp.float32)
        w = self.check_preference(preference)
        if obs.shape[-3:] != self.env.observation_shape:
            raise ValueError(
                f"observation has shape {obs.shape}, expected (..., "
                f"{', '.join(map(str, self.env.observation_shape))}) for {self.env_id}"
            )
        w = jnp.broadcast_to(w, (*obs.shape[:-3], self.num_objectives))
        return self._forward(self.params, obs, w)

    def logits(self, obs, preference) -> jax.Array:
        """Action logits ``(..., A)``."""
        return self._batched(obs, preference)[0]

    def values(self, obs, preference) -> jax.Array:
        """Per-objective values ``(..., K)``; ``w . values`` is the scalarised value."""
        return self._batched(obs, preference)[1]

    def act(self, obs, preference, key: jax.Array, greedy: bool = False) -> jax.Array:
        """Sample (or, with ``greedy``, take the most likely) action ``(...)`` int32."""
        logits = self.logits(obs, preference)
        if greedy:
            return jnp.argmax(logits, axis=-1)
        return jax.random.categorical(key, logits)


def policy_from_params(config: PPOConfig, params: dict, meta: dict | None = None) -> Policy:
    env, env_params = make(config.env_id)
    return Policy(make_network(config, env), params, config, env, env_params, meta or {})


def load_policy(path: str | Path) -> Policy:
    """Load a policy from a run directory (its newest checkpoint) or a checkpoint file."""
    file = latest_checkpoint(Path(path))
    meta, arrays = read_checkpoint(file)
    try:
        config = PPOConfig.from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{file} has an invalid config in its header ({err})") from err
    env, _ = make(config.env_id)
    network = make_network(config, env)
    template = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    params = unflatten_named(template, arrays, "state/params")
    return policy_from_params(
        config, jax.tree.map(jnp.asarray, params), {**meta, "file": str(file)}
    )
