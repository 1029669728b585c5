"""A trained policy reloaded for inference: ``load_policy(path).act(obs, preference, key)``.

``Policy.eval(obs, w)`` and ``Policy.gamma`` are the interface MORL-Baselines' evaluation
helpers (``eval_mo``, ``policy_evaluation_mo``) call, so a trained policy can be evaluated by
them on the MO-Gymnasium environment it was trained on.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.checkpoint import (
    MAX_CHECKPOINT_BYTES,
    CheckpointError,
    read_latest_checkpoint,
    require_finite,
    unflatten_named,
)
from gpbppo.distributions import Distribution
from gpbppo.envs.kinds import EnvKind
from gpbppo.envs.registry import env_kind, load_env
from gpbppo.networks import (
    ActorCritic,
    MLPActorCritic,
    action_distribution,
    init_params,
    make_network,
)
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

    def with_symmetry(self, symmetry: str | None) -> Policy:
        """This policy's parameters in the network averaged over ``symmetry`` (``PPOConfig.
        symmetry``: "none", "flips", "dihedral"), e.g. a run trained without it, evaluated
        with it: test-time averaging over the grid's symmetries, ``|G|`` times the forward
        compute. ``None`` or the run's own symmetry: this policy."""
        if symmetry is None or symmetry == self.config.symmetry:
            return self
        config = dataclasses.replace(self.config, symmetry=symmetry).validate()
        network = make_network(config, self.env, self.env_params)
        meta = {**self.meta, "trained_symmetry": self.config.symmetry}
        return Policy(network, self.params, config, self.env, self.env_params, meta)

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
        """``(logits (..., A), values (..., K))`` (for continuous actions ``(mean, log_std)``
        in place of the logits, ``networks.action_distribution``) without validating
        ``preference``: for loops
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
        """Action logits ``(..., A)`` (discrete actions; ``distribution`` for either kind)."""
        return self._batched(obs, preference)[0]

    def distribution(self, obs, preference) -> Distribution:
        """The action distribution (``distributions.Categorical`` or ``DiagGaussian``) at a
        batch of observations."""
        return action_distribution(self.network, self._batched(obs, preference)[0])

    def greedy(self, obs, preference) -> jax.Array:
        """The greedy actions (the distribution's mode) without validating ``preference``,
        as ``forward``: for evaluation loops."""
        return action_distribution(self.network, self.forward(obs, preference)[0]).mode()

    def values(self, obs, preference) -> jax.Array:
        """Per-objective values ``(..., K)``; ``w . values`` is the scalarised value."""
        return self._batched(obs, preference)[1]

    def act(self, obs, preference, key: jax.Array, greedy: bool = False) -> jax.Array:
        """Sample (or, with ``greedy``, take the most likely) action: ``(...)`` int32, or
        ``(..., A)`` float32 for continuous actions."""
        dist = self.distribution(obs, preference)
        return dist.mode() if greedy else dist.sample(key)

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

    def eval(self, obs, w) -> int | np.ndarray:
        """The greedy action for one observation under preference ``w`` (``int``, or ``(A,)``
        float32 for continuous actions): the agent interface of MORL-Baselines' ``eval_mo`` /
        ``policy_evaluation_mo``."""
        obs = np.asarray(obs, np.float32)
        if obs.shape != tuple(self.env.observation_shape):
            raise ValueError(
                f"eval takes one observation of shape {tuple(self.env.observation_shape)}, "
                f"got a batch {tuple(np.shape(obs))}; use act(..., greedy=True) for batches"
            )
        action = np.asarray(self.distribution(obs, np.asarray(w, np.float32)).mode())
        return action if action.ndim else int(action)


def policy_from_params(
    config: PPOConfig, params: dict, meta: dict | None = None, env=None, env_params=None
) -> Policy:
    """The policy of ``params`` trained with ``config``. ``env`` (with its ``env_params``):
    the environment already built for ``config`` (a trainer's), else it is built here."""
    if env is None:
        loaded = load_env(config.env_id, config.rollout, config.observe_time)
        env, env_params = loaded.env, loaded.params
    return Policy(
        make_network(config, env, env_params), params, config, env, env_params, meta or {}
    )


def _matches(value, hint) -> bool:
    """Whether a JSON value has the type of a ``PPOConfig`` field annotation (``int``,
    ``float``, ``bool``, ``str``, ``tuple[X, ...]``, ``X | None``); JSON has no tuples
    (lists stand for them) and writes a float field's integral value as an integer."""
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        return any(_matches(value, arg) for arg in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if typing.get_origin(hint) is tuple:
        element = typing.get_args(hint)[0]
        return isinstance(value, list | tuple) and all(_matches(v, element) for v in value)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, hint) if isinstance(hint, type) else True


def config_from_header(file: Path, meta: dict) -> PPOConfig:
    """The ``PPOConfig`` a checkpoint's header (or ``run.json``) records, type-checked field by
    field against the dataclass and validated; ``CheckpointError`` naming the file and the
    field otherwise (a header is data from disk: a string ``gamma`` or a missing config must
    be one line, not a ``TypeError`` deep in training)."""
    raw = meta.get("config") if isinstance(meta, dict) else None
    if not isinstance(raw, dict):
        raise CheckpointError(f"{file} has no config in its header (expected a JSON object)")
    hints = typing.get_type_hints(PPOConfig)
    for name, value in raw.items():
        # env_id: an id, or a variant's whole definition (an object), resolved by from_dict
        if name in hints and name != "env_id" and not _matches(value, hints[name]):
            hint = hints[name]
            expected = hint.__name__ if isinstance(hint, type) else str(hint)
            raise CheckpointError(
                f"{file} has an invalid config in its header: {name} is {value!r}, expected "
                f"{expected}"
            )
    try:
        return PPOConfig.from_dict(raw).validate()
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{file} has an invalid config in its header ({err})") from err


def abstract_params(network, obs_shape: tuple[int, ...], file: Path | str = "the config"):
    """The parameter tree ``init_params`` would make, as ``jax.ShapeDtypeStruct``s (nothing
    allocated); ``CheckpointError`` if it would hold more than ``MAX_CHECKPOINT_BYTES``, so a
    header asking for a huge network is refused before anything of that size exists."""
    template = jax.eval_shape(
        lambda key: init_params(network, key, obs_shape), jax.random.PRNGKey(0)
    )
    nbytes = sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(template))
    if nbytes > MAX_CHECKPOINT_BYTES:
        raise CheckpointError(
            f"{file}: its config asks for a network of {nbytes / 2**30:.1f} GiB of parameters, "
            f"over the {MAX_CHECKPOINT_BYTES / 2**30:.0f} GiB a checkpoint may hold"
        )
    return template


def load_policy(path: str | Path) -> Policy:
    """Load a policy from a run directory (its newest good checkpoint: a corrupt, mismatched
    or non-finite newer one is skipped with a warning) or a checkpoint file.

    Only the parameters are read from the file, each after its declared shape was checked
    against the network the header's (validated) config describes."""

    def build(file: Path, meta: dict, arrays) -> Policy:
        config = config_from_header(file, meta)
        loaded = load_env(config.env_id, config.rollout, config.observe_time)
        network = make_network(config, loaded.env, loaded.params)
        template = abstract_params(network, loaded.env.observation_shape, file)
        params = unflatten_named(template, arrays, "state/params")
        require_finite(params, file, "state/params")
        params = jax.tree.map(jnp.asarray, params)
        return Policy(
            network, params, config, loaded.env, loaded.params, {**meta, "file": str(file)}
        )

    return read_latest_checkpoint(Path(path), build)[1]
