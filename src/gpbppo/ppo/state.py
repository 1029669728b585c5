"""What a training run carries between updates and what an update stores: ``RunnerState``
(with its ``RewardStats``), the rollout's ``Transition`` and the learner's ``Minibatch`` (with
the ``Relabel`` of its transitions under other preferences). Pytrees, so they pass through
``jit``, ``scan`` and ``vmap``; ``ppo.train.PPO`` and ``ppo.host.HostPPO`` build and consume
them, ``training`` checkpoints ``RunnerState``.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
import optax

from gpbppo.struct import pytree_dataclass


@pytree_dataclass
class RewardStats:
    """Running variance of the discounted scalarised return (for ``normalize_rewards``)."""

    mean: jax.Array  # ()
    var: jax.Array  # ()
    count: jax.Array  # ()
    discounted: jax.Array  # (num_envs,)


@pytree_dataclass
class RunnerState:
    """Everything one training run carries from update to update.

    ``episode_length`` is newer than the first checkpoints: one that lacks it resumes with
    zeros there (``LATER_FIELDS``), which only shortens the first ``charts/episodic_length``
    of the episodes running at the resume. Checkpoints of earlier versions also hold
    ``fixed_preference`` (standard PPO's preference,
    a 1/K placeholder for GPB PPO): a fixed preference is ``preference``'s rows, so the field
    is gone and loading such a checkpoint ignores that array.
    """

    params: dict
    opt_state: optax.OptState
    env_state: Any  # the JAX envs' states, batched over (num_envs,); None on the host path
    obs: jax.Array  # (num_envs, *observation_shape)
    preference: jax.Array  # (num_envs, K); in the "fixed" mode every row is the preference
    episodes_since_resample: jax.Array  # (num_envs,) int32
    episode_return: jax.Array  # (num_envs,) scalarised return of the running episode
    episode_rewards: jax.Array  # (num_envs, K) objective rewards of the running episode
    episode_length: jax.Array  # (num_envs,) int32 steps of the running episode
    reward_stats: RewardStats
    key: jax.Array
    update: jax.Array  # () int32, updates done so far


@pytree_dataclass
class Transition:
    """One rollout step of every env: the stored tuple (s, a, r_vec, w, done) plus PPO extras."""

    obs: jax.Array  # (N, *observation_shape)
    action: jax.Array  # (N,) int32, or (N, A) float32 for continuous actions
    log_prob: jax.Array  # (N,)
    value: jax.Array  # (N, K)
    reward: jax.Array  # (N, K)
    preference: jax.Array  # (N, K)
    terminated: jax.Array  # (N,)
    done: jax.Array  # (N,)
    next_obs: jax.Array  # (N, *observation_shape) the observation reached, before auto-reset
    episode_return: jax.Array  # (N,) the finished episode's return where done
    episode_rewards: jax.Array  # (N, K) the finished episode's objective rewards where done
    episode_length: jax.Array  # (N,) int32 the finished episode's length where done


# RunnerState fields added after checkpoints were first written: restored from the fresh
# runner's values where a checkpoint lacks them (``later_field_defaults``)
LATER_FIELDS = ("episode_length",)


def later_field_defaults(template: RunnerState, arrays: dict, prefix: str = "state") -> dict:
    """``arrays`` (a checkpoint's ``{prefix/field: array}``) with each ``LATER_FIELDS`` array
    it lacks taken from ``template`` (a fresh ``init``), so older checkpoints still resume."""
    missing = {
        f"{prefix}/{name}": np.asarray(getattr(template, name))
        for name in LATER_FIELDS
        if f"{prefix}/{name}" not in arrays
    }
    return {**arrays, **missing}


@pytree_dataclass
class Relabel:
    """The batch's transitions scored under ``M = config.relabel_preferences`` other
    preferences (``PPO.relabel``): what the loss needs to learn from each as if it had been
    played with that preference. Leading axes ``(B, M)`` in a ``Minibatch``, ``(T, N, M)``
    while built."""

    preference: jax.Array  # (B, M, K) the other preference
    log_prob: jax.Array  # (B, M) the acting parameters' log-probability of the action under it
    advantage: jax.Array  # (B, M) scalarised V-trace advantage under it
    target: jax.Array  # (B, M, K) V-trace value targets under it


@pytree_dataclass
class Minibatch:
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    preference: jax.Array
    advantage: jax.Array  # (B,) scalarised
    target: jax.Array  # (B, K) per-objective value targets
    relabel: Relabel | None = None  # with config.relabel_preferences > 0
