"""A trained policy reloaded for inference: ``load_policy(path).act(obs, preference, key)``.

``Policy.eval(obs, w)`` and ``Policy.gamma`` are the interface MORL-Baselines' evaluation
helpers (``eval_mo``, ``policy_evaluation_mo``) call, so a trained policy can be evaluated by
them on the MO-Gymnasium environment it was trained on.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.checkpoint import CheckpointError, read_latest_checkpoint, unflatten_named
from gpbppo.envs.kinds import EnvKind
from gpbppo.envs.registry import env_kind, load_env
from gpbppo.networks import ActorCritic, MLPActorCritic, init_params, make_network
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import validate_preference


@dataclass(frozen=True, eq=False)
class Policy:
    """A preference-conditioned policy with its environment.

    ``act``, ``logits`` and ``values`` take one observation (``env.observation_shape``: ``(H, W,
    C)`` for the gathering grids, ``(D,)`` for vector observations) or a batch ``(..., *shape)``
    with a preference ``(K,)`` (shared) or ``(..., K)``, and validate the preference: they are
    the API boundary. Loops that validated their preferences once call ``forward``.
    """

    network: ActorCritic | MLPActorCritic
    params: dict
    config: PPOConfig
    env: Any  # the JAX environment, or a ``HostEnvSpec`` for a host-side MO-Gymnasium env
    env_params: Any  # None for a host-side env
    meta: dict

    @property
    def env_id(self) -> str:
        return self.config.env_id

    @property
    def num_objectives(self) -> int:
        return self.env.num_objectives

    @cached_property
    def env_kind(self) -> EnvKind:
        """What the environment is (stepped in JAX or on the host, a gathering grid or not)."""
        return env_kind(self.config.env_id, self.config.rollout)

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
        return self.forward(obs, self.check_preference(preference))

    def forward(self, obs, preference) -> tuple[jax.Array, jax.Array]:
        """``(logits (..., A), values (..., K))`` without validating ``preference``: for loops
        over environment steps whose preferences were validated once, before the loop (the
        public methods validate on every call). ``obs`` is checked against the observation
        shape (cheap: shapes only)."""
        obs = jnp.asarray(obs, jnp.float32)
        w = jnp.asarray(preference, jnp.float32)
        shape = tuple(self.env.observation_shape)
        if obs.shape[obs.ndim - len(shape) :] != shape:
            raise ValueError(
                f"observation has shape {obs.shape}, expected (..., "
                f"{', '.join(map(str, shape))}) for {self.env_id}"
            )
        w = jnp.broadcast_to(w, (*obs.shape[: obs.ndim - len(shape)], self.num_objectives))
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

    def require_gathering(self, what: str) -> Policy:
        """``self`` if it was trained on a gathering grid (docs/spec.md §1), which ``what`` needs
        (the thesis' protocols, play, demonstrations, the explorer); else ``ValueError``."""
        if not self.env_kind.gathering:
            raise ValueError(
                f"{what} needs a policy trained on a gathering environment (gather-2obj, "
                f"gather-3obj); this one was trained on {self.env_id}: evaluate it with "
                "`gpbppo evaluate RUN` (MORL-Baselines' protocol)"
            )
        return self

    @property
    def gamma(self) -> float:
        """The discount the policy was trained with (MORL-Baselines' ``agent.gamma``)."""
        return float(self.config.gamma)

    def eval(self, obs, w) -> int:
        """The greedy action (``int``) for one observation under preference ``w``: the agent
        interface of MORL-Baselines' ``eval_mo`` / ``policy_evaluation_mo``."""
        logits = self.logits(np.asarray(obs, np.float32), np.asarray(w, np.float32))
        if logits.ndim != 1:
            raise ValueError(
                f"eval takes one observation of shape {tuple(self.env.observation_shape)}, "
                f"got a batch {tuple(np.shape(obs))}; use act(..., greedy=True) for batches"
            )
        return int(jnp.argmax(logits))


def policy_from_params(
    config: PPOConfig, params: dict, meta: dict | None = None, env=None, env_params=None
) -> Policy:
    """The policy of ``params`` trained with ``config``. ``env`` (with its ``env_params``):
    the environment already built for ``config`` (a trainer's), else it is built here."""
    if env is None:
        loaded = load_env(config.env_id, config.rollout, config.observe_time)
        env, env_params = loaded.env, loaded.params
    return Policy(make_network(config, env), params, config, env, env_params, meta or {})


def load_policy(path: str | Path) -> Policy:
    """Load a policy from a run directory (its newest good checkpoint: a corrupt or
    mismatched newer one is skipped with a warning) or a checkpoint file."""

    def build(file: Path, meta: dict, arrays: dict) -> Policy:
        try:
            config = PPOConfig.from_dict(meta["config"])
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(f"{file} has an invalid config in its header ({err})") from err
        loaded = load_env(config.env_id, config.rollout, config.observe_time)
        network = make_network(config, loaded.env)
        template = init_params(network, jax.random.PRNGKey(0), loaded.env.observation_shape)
        params = unflatten_named(template, arrays, "state/params")
        params = jax.tree.map(jnp.asarray, params)
        return Policy(
            network, params, config, loaded.env, loaded.params, {**meta, "file": str(file)}
        )

    return read_latest_checkpoint(Path(path), build)[1]
