"""Action distributions: what the actor head's outputs mean, for the trainer and the evaluators.

One interface for both kinds of action space, so the trainer (``PPO.policy_step``, ``PPO.loss``)
and every evaluator (``evaluation.episodes.act``, ``Policy``, ``evaluation.mo``) have one code
path: ``sample(key)``, ``log_prob(action)``, ``entropy()``, ``mode()`` (the greedy action),
``action_shape`` and ``dtype``.

- ``Categorical(logits (B, A))``: discrete actions ``(B,)`` int32.
- ``DiagGaussian(mean (B, D), log_std (B, D), squash)``: continuous actions ``(B, D)``
  float32, independent per dimension; with ``squash`` the Gaussian sample ``u`` is passed
  through ``tanh`` (actions in ``(-1, 1)``) and the log-probability carries the change of
  variables, ``log pi(a) = log N(u) - sum_d log(1 - tanh(u_d)^2)``.

Hand-written rather than distrax or TensorFlow Probability: neither is a dependency of the
package (nor installed where it is developed), and the four methods below are all the trainer
needs; ``tests/ppo/test_continuous.py`` checks them against SciPy and numerical integration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from gpbppo.struct import pytree_dataclass, static_field

LOG_2PI = math.log(2.0 * math.pi)
# a squashed action is stored as tanh(u) and its log-probability needs u = atanh(a): actions
# are kept this far inside (-1, 1) before atanh (float32's tanh reaches 1.0 at |u| ~ 9)
SQUASH_EPS = 1e-6


@pytree_dataclass
class Categorical:
    """A categorical distribution per row of ``logits (..., A)``; actions ``(...)`` int32."""

    logits: jax.Array

    @property
    def action_shape(self) -> tuple[int, ...]:
        """The shape of one action: ``()``."""
        return ()

    @property
    def dtype(self):
        return jnp.int32

    def log_probs(self) -> jax.Array:
        """``(..., A)`` log-probability of every action."""
        return jax.nn.log_softmax(self.logits)

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.categorical(key, self.logits).astype(jnp.int32)

    def log_prob(self, action: jax.Array) -> jax.Array:
        """``(...)`` log-probability of ``action (...)``."""
        chosen = jnp.take_along_axis(self.log_probs(), action[..., None].astype(jnp.int32), -1)
        return chosen.squeeze(-1)

    def entropy(self) -> jax.Array:
        log_probs = self.log_probs()
        return -jnp.sum(jnp.exp(log_probs) * log_probs, axis=-1)

    def mode(self) -> jax.Array:
        """The most likely action."""
        return jnp.argmax(self.logits, axis=-1).astype(jnp.int32)


def _log1m_tanh_squared(u: jax.Array) -> jax.Array:
    """``log(1 - tanh(u)^2)``, stable for any ``u``: ``2 (log 2 - u - softplus(-2 u))``
    (``1 - tanh^2`` underflows to 0 in float32 from ``|u| ~ 9``, where this stays exact)."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


@pytree_dataclass
class DiagGaussian:
    """A Gaussian with diagonal covariance per row: ``mean (..., D)``, ``log_std (..., D)``;
    with ``squash`` (static) the actions are ``tanh`` of its samples, in ``(-1, 1)``.

    ``entropy()`` is the base Gaussian's, also when squashed: the squashed distribution's has
    no closed form, and the base one is what PPO implementations regularise (a single-sample
    estimate would add noise to the loss). ``mode()`` is ``tanh(mean)`` when squashed (the
    image of the Gaussian's mode; the squashed density's own mode can differ)."""

    mean: jax.Array
    log_std: jax.Array
    squash: bool = static_field(default=False)

    @property
    def action_shape(self) -> tuple[int, ...]:
        """The shape of one action: ``(D,)``."""
        return self.mean.shape[-1:]

    @property
    def dtype(self):
        return jnp.float32

    def sample(self, key: jax.Array) -> jax.Array:
        noise = jax.random.normal(key, self.mean.shape, jnp.float32)
        u = self.mean + jnp.exp(self.log_std) * noise
        return jnp.tanh(u) if self.squash else u

    def _base_log_prob(self, u: jax.Array) -> jax.Array:
        z = (u - self.mean) * jnp.exp(-self.log_std)
        return jnp.sum(-0.5 * z**2 - self.log_std - 0.5 * LOG_2PI, axis=-1)

    def log_prob(self, action: jax.Array) -> jax.Array:
        """``(...)`` log-density of ``action (..., D)`` (summed over the dimensions)."""
        if not self.squash:
            return self._base_log_prob(action)
        u = jnp.arctanh(jnp.clip(action, -1.0 + SQUASH_EPS, 1.0 - SQUASH_EPS))
        return self._base_log_prob(u) - jnp.sum(_log1m_tanh_squared(u), axis=-1)

    def entropy(self) -> jax.Array:
        """``(...)``: the base Gaussian's entropy, ``sum_d (log_std_d + (1 + log 2 pi) / 2)``."""
        return jnp.sum(self.log_std + 0.5 * (1.0 + LOG_2PI), axis=-1)

    def mode(self) -> jax.Array:
        return jnp.tanh(self.mean) if self.squash else self.mean


Distribution = Categorical | DiagGaussian


@dataclass(frozen=True)
class GaussianHead:
    """How an actor head parameterises a ``DiagGaussian`` (hashable: a network attribute).

    Attributes:
        squash: actions are ``tanh`` of the Gaussian's samples (``PPOConfig.squash_actions``).
        log_std_init: the initial log standard deviation (``PPOConfig.log_std_init``).
        state_dependent_std: the log-std is an output of the actor head (clipped to
            ``LOG_STD_BOUNDS``) instead of one parameter vector shared by every state.
    """

    squash: bool = False
    log_std_init: float = 0.0
    state_dependent_std: bool = False

    # a state-dependent log-std is clipped here: a network output can run off where a
    # shared parameter moves only as fast as the optimiser lets it
    LOG_STD_BOUNDS = (-5.0, 2.0)

    def distribution(self, mean: jax.Array, log_std: jax.Array) -> DiagGaussian:
        return DiagGaussian(mean, log_std, self.squash)


__all__ = ["Categorical", "DiagGaussian", "Distribution", "GaussianHead", "SQUASH_EPS"]
