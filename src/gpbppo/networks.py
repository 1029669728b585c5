"""The GPB PPO actor-critic (SPEC §3): CNN trunk over the preference-augmented grid, a dense
layer, the raw preference concatenated again, an actor head and a vector critic head.

Shapes: ``obs (..., H, W, C)``, ``preference (..., K)`` -> ``logits (..., A)``, ``values (..., K)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def augment(obs: jax.Array, preference: jax.Array) -> jax.Array:
    """The thesis' state augmentation: append ``K`` constant planes holding ``w_i``.

    ``obs (..., H, W, C)``, ``preference (..., K)`` -> ``(..., H, W, C + K)``.
    """
    planes = jnp.broadcast_to(
        preference[..., None, None, :], (*obs.shape[:-1], preference.shape[-1])
    )
    return jnp.concatenate([obs, planes.astype(obs.dtype)], axis=-1)


def shifted_patches(x: jax.Array) -> jax.Array:
    """3x3 "same" neighbourhoods as channels: ``(B, H, W, C) -> (B, H, W, 9 C)``.

    Why: on XLA:CPU the gradient of ``lax.conv`` inside ``lax.scan`` is ~10x slower than a
    dense layer over these nine shifted slices, which computes exactly the same convolution.
    """
    height, width = x.shape[-3], x.shape[-2]
    padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    views = [padded[:, dy : dy + height, dx : dx + width, :] for dy in range(3) for dx in range(3)]
    return jnp.concatenate(views, axis=-1)


class Conv3x3(nn.Module):
    """A 3x3, stride-1, zero-padded convolution computed as one matmul over shifted slices.

    The kernel is stored as ``(9 C, features)`` in (dy, dx, c) order, so
    ``kernel.reshape(3, 3, C, features)`` is the equivalent ``lax.conv`` HWIO kernel.
    """

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.orthogonal(np.sqrt(2))

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return nn.Dense(self.features, kernel_init=self.kernel_init)(shifted_patches(x))


class ActorCritic(nn.Module):
    """Preference-conditioned actor and vector critic.

    Attributes:
        num_actions: size of the discrete action space.
        num_objectives: ``K``; the critic predicts one value per objective.
        conv_features: channels of each 3x3 conv layer of the trunk.
        trunk_features: width of the dense layer after the trunk.
        head_features: hidden width of the actor and critic heads (2 dense layers each).
    """

    num_actions: int
    num_objectives: int
    conv_features: Sequence[int] = (32, 32)
    trunk_features: int = 128
    head_features: int = 128

    @nn.compact
    def __call__(self, obs: jax.Array, preference: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch_shape = obs.shape[:-3]
        x = augment(obs, preference).reshape(
            -1, *obs.shape[-3:-1], obs.shape[-1] + preference.shape[-1]
        )
        w = preference.reshape(-1, preference.shape[-1])
        for features in self.conv_features:
            x = nn.relu(Conv3x3(features)(x))
        x = x.reshape(x.shape[0], -1)
        ortho = nn.initializers.orthogonal
        x = nn.relu(nn.Dense(self.trunk_features, kernel_init=ortho(np.sqrt(2)))(x))
        x = jnp.concatenate([x, w], axis=-1)  # the raw preference, concatenated again

        a = nn.relu(nn.Dense(self.head_features, kernel_init=ortho(np.sqrt(2)))(x))
        logits = nn.Dense(self.num_actions, kernel_init=ortho(0.01))(a)
        v = nn.relu(nn.Dense(self.head_features, kernel_init=ortho(np.sqrt(2)))(x))
        values = nn.Dense(self.num_objectives, kernel_init=ortho(1.0))(v)
        return (
            logits.reshape(*batch_shape, self.num_actions),
            values.reshape(*batch_shape, self.num_objectives),
        )


def init_params(network: ActorCritic, key: jax.Array, obs_shape: tuple[int, ...]) -> dict:
    """Initialise parameters for one network (call once per seed, then stack: vmapping the
    orthogonal initialiser was seen to hang under jit)."""
    obs = jnp.zeros((1, *obs_shape), jnp.float32)
    w = jnp.full((1, network.num_objectives), 1.0 / network.num_objectives, jnp.float32)
    return network.init(key, obs, w)
