"""GAE and the clipped surrogate against independent reference computations."""

import jax.numpy as jnp
import numpy as np

from gpbppo.ppo.losses import clipped_surrogate, gae, scalarize


def reference_gae(rewards, values, next_values, terminated, done, gamma, lam):
    """Plain-loop GAE, written independently of the scan implementation."""
    steps = len(rewards)
    advantages = np.zeros_like(rewards)
    running = np.zeros_like(rewards[0])
    for t in reversed(range(steps)):
        bootstrap = 0.0 if terminated[t] else gamma * next_values[t]
        delta = rewards[t] + bootstrap - values[t]
        running = delta if done[t] else delta + gamma * lam * running
        advantages[t] = running
    return advantages


def test_gae_matches_reference_with_truncation_and_termination():
    rng = np.random.default_rng(0)
    steps, envs = 12, 3
    rewards = rng.normal(size=(steps, envs)).astype(np.float32)
    values = rng.normal(size=(steps, envs)).astype(np.float32)
    next_values = rng.normal(size=(steps, envs)).astype(np.float32)
    terminated = np.zeros((steps, envs), bool)
    truncated = np.zeros((steps, envs), bool)
    terminated[4, 0] = True
    truncated[7, 1] = truncated[2, 2] = True
    done = terminated | truncated
    adv, targets = gae(
        jnp.asarray(rewards),
        jnp.asarray(values),
        jnp.asarray(next_values),
        jnp.asarray(terminated),
        jnp.asarray(done),
        0.9,
        0.8,
    )
    for e in range(envs):
        expected = reference_gae(
            rewards[:, e], values[:, e], next_values[:, e], terminated[:, e], done[:, e], 0.9, 0.8
        )
        np.testing.assert_allclose(np.asarray(adv)[:, e], expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(targets), np.asarray(adv) + values, atol=1e-6)


def test_truncation_bootstraps_from_final_value():
    # one step, truncated: advantage = r + gamma * V(final) - V(s)
    adv, _ = gae(
        jnp.array([[1.0]]),
        jnp.array([[0.5]]),
        jnp.array([[2.0]]),
        jnp.array([[False]]),
        jnp.array([[True]]),
        0.9,
        0.95,
    )
    np.testing.assert_allclose(np.asarray(adv), [[1.0 + 0.9 * 2.0 - 0.5]], rtol=1e-6)
    # the same step terminated: no bootstrap
    adv, _ = gae(
        jnp.array([[1.0]]),
        jnp.array([[0.5]]),
        jnp.array([[2.0]]),
        jnp.array([[True]]),
        jnp.array([[True]]),
        0.9,
        0.95,
    )
    np.testing.assert_allclose(np.asarray(adv), [[0.5]], rtol=1e-6)


def test_vector_gae_scalarises_to_scalar_gae():
    rng = np.random.default_rng(1)
    steps, envs, k = 10, 4, 3
    rewards = rng.normal(size=(steps, envs, k)).astype(np.float32)
    values = rng.normal(size=(steps, envs, k)).astype(np.float32)
    next_values = rng.normal(size=(steps, envs, k)).astype(np.float32)
    w = rng.dirichlet(np.ones(k), size=(steps, envs)).astype(np.float32)
    done = rng.random((steps, envs)) < 0.2
    terminated = done & (rng.random((steps, envs)) < 0.5)
    args = (jnp.asarray(terminated), jnp.asarray(done), 0.995, 0.98)
    # holds when w is constant within an episode, as in training; use a per-env constant w
    w_const = np.broadcast_to(w[0], w.shape)
    vector_adv, _ = gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), *args)
    scalar_adv, _ = gae(
        scalarize(jnp.asarray(rewards), w_const),
        scalarize(jnp.asarray(values), w_const),
        scalarize(jnp.asarray(next_values), w_const),
        *args,
    )
    np.testing.assert_allclose(
        np.asarray(scalarize(vector_adv, w_const)), np.asarray(scalar_adv), rtol=1e-4, atol=1e-5
    )


def test_clipped_surrogate_hand_computed():
    log_prob = jnp.log(jnp.array([1.5, 0.5, 1.05]))
    old = jnp.zeros(3)
    adv = jnp.array([1.0, -1.0, 2.0])
    loss, clipfrac = clipped_surrogate(log_prob, old, adv, 0.1)
    expected = -np.mean([min(1.5 * 1, 1.1 * 1), min(0.5 * -1, 0.9 * -1), min(1.05 * 2, 1.05 * 2)])
    np.testing.assert_allclose(float(loss), expected, rtol=1e-6)
    np.testing.assert_allclose(float(clipfrac), 2 / 3, rtol=1e-6)
