"""The maths of PPO as importable functions: GAE over vector rewards (with optional truncated
importance weights, for learning from a rollout under other preferences) and the clipped loss."""

from __future__ import annotations

import jax
import jax.numpy as jnp

# ``w . x`` over the last axis, for the loss and the trainer: the package's one scalarisation
from gpbppo.preferences import scalarize as scalarize


def gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    done: jax.Array,
    gamma: float,
    gae_lambda: float,
    importance: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation, backwards over time.

    With ``importance``, the rollout was played by another policy than the one evaluated
    (``values`` and ``next_values`` are the evaluated policy's critic): each step's TD error and
    the trace through it are weighted by the truncated importance ratio ``rho_t = min(1,
    pi(a_t|s_t) / mu(a_t|s_t))``, ``A_t = rho_t (delta_t + gamma lambda A_{t+1})``. That is
    V-trace (Espeholt et al., 2018) with both truncation levels at 1 and lambda in the trace;
    its targets ``A + values`` are V-trace's, and with ``rho = 1`` it is GAE exactly.

    Args:
        rewards: ``(T, N, ...)``, e.g. ``(T, N, K)`` vector rewards or ``(T, N)`` scalars.
        values: ``(T, N, ...)`` value of the observation each step started from.
        next_values: ``(T, N, ...)`` value of the observation each step reached (before any
            auto-reset), so truncated episodes bootstrap from their true last state.
        terminated: ``(T, N)`` the reached state is terminal (no bootstrap).
        done: ``(T, N)`` the episode ended (terminated or truncated): the recursion stops.
        importance: ``(T, N)`` truncated importance ratios in [0, 1], or None (on-policy).

    Returns:
        ``(advantages, targets)``, both shaped like ``rewards``; ``targets = advantages + values``.
    """
    extra = (1,) * (rewards.ndim - terminated.ndim)
    not_terminal = 1.0 - terminated.reshape(*terminated.shape, *extra).astype(rewards.dtype)
    not_done = 1.0 - done.reshape(*done.shape, *extra).astype(rewards.dtype)
    deltas = rewards + gamma * next_values * not_terminal - values
    if importance is None:
        weights = jnp.ones_like(not_done)
    else:
        weights = importance.reshape(*importance.shape, *extra).astype(rewards.dtype)

    def backwards(carry, inputs):
        delta, keep, weight = inputs
        advantage = weight * (delta + gamma * gae_lambda * keep * carry)
        return advantage, advantage

    _, advantages = jax.lax.scan(
        backwards, jnp.zeros_like(deltas[0]), (deltas, not_done, weights), reverse=True
    )
    return advantages, advantages + values


def clipped_surrogate(
    log_prob: jax.Array, old_log_prob: jax.Array, advantages: jax.Array, clip_eps: float
) -> tuple[jax.Array, jax.Array]:
    """PPO's clipped policy loss (to minimise) and the fraction of clipped ratios."""
    ratio = jnp.exp(log_prob - old_log_prob)
    unclipped = ratio * advantages
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
    loss = -jnp.minimum(unclipped, clipped).mean()
    clipfrac = (jnp.abs(ratio - 1.0) > clip_eps).mean()
    return loss, clipfrac


def normalize(x: jax.Array, eps: float = 1e-8) -> jax.Array:
    """Zero-mean, unit-std over all entries."""
    return (x - x.mean()) / (x.std() + eps)
