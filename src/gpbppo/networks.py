"""The GPB PPO actor-critic (docs/spec.md §3): CNN trunk over the preference-augmented grid, a dense
layer, the raw preference concatenated again, an actor head and a vector critic head; and its
MLP twin for vector observations (MO-Gymnasium environments), which shares the heads.

Shapes: ``obs (..., H, W, C)`` (or ``(..., D)`` for the MLP), ``preference (..., K)`` ->
``logits (..., A)``, ``values (..., K)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:  # annotations only: the config's package imports this module
    from gpbppo.ppo.config import PPOConfig


def augment(obs: jax.Array, preference: jax.Array) -> jax.Array:
    """The thesis' state augmentation: append ``K`` constant planes holding ``w_i``.

    ``obs (..., H, W, C)``, ``preference (..., K)`` -> ``(..., H, W, C + K)``.
    """
    planes = jnp.broadcast_to(
        preference[..., None, None, :], (*obs.shape[:-1], preference.shape[-1])
    )
    return jnp.concatenate([obs, planes.astype(obs.dtype)], axis=-1)


_DIMENSIONS = ("NHWC", "HWIO", "NHWC")


@jax.custom_batching.custom_vmap
def _conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``lax.conv``, stride 1, "SAME" padding, NHWC x HWIO -> NHWC; batched by ``_vmap_conv``."""
    return jax.lax.conv_general_dilated(x, kernel, (1, 1), "SAME", dimension_numbers=_DIMENSIONS)


@_conv.def_vmap
def _vmap_conv(axis_size, in_batched, x, kernel):
    """vmap of a convolution: a batch of inputs with one kernel folds into the conv's own batch
    dimension; a batch of kernels (vmapped training runs) is mapped one kernel at a time.

    Why: vmap's default turns per-run kernels into one grouped convolution, which XLA:CPU runs
    on a slow path (ten vmapped runs trained at 0.3x the speed of the same runs in sequence).
    """
    x_batched, kernel_batched = in_batched
    if not kernel_batched:
        out = _conv(x.reshape(-1, *x.shape[2:]), kernel)
        return out.reshape(axis_size, -1, *out.shape[1:]), True
    if not x_batched:
        x = jnp.broadcast_to(x, (axis_size, *x.shape))
    return jax.lax.map(lambda pair: _conv(*pair), (x, kernel)), True


@jax.custom_vjp
def conv3x3(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """3x3, stride-1, zero-padded ("SAME") convolution: ``x (B, H, W, C)``, ``kernel (3, 3, C,
    F)`` (HWIO) -> ``(B, H, W, F)``, with a hand-written gradient.

    Why a custom VJP: inside ``lax.scan`` XLA:CPU runs autodiff's batch-grouped kernel-gradient
    convolution on a slow path (measured ~40x slower than the same op outside the loop, 95 ms
    vs 2.3 ms at B=128, 8x8x32). The input gradient stays a convolution; the kernel gradient
    is one matmul over channel-major patches (``_kernel_gradient``). Training steps/s vs
    the earlier shifted-slice ("im2col") network: ~1.4x on gather-2obj, ~1.9x on gather-3obj.
    """
    return _conv(x, kernel)


def _conv3x3_forward(x, kernel):
    return _conv(x, kernel), (x, kernel)


@jax.custom_batching.custom_vmap
def _kernel_gradient(x: jax.Array, grad: jax.Array) -> jax.Array:
    """``(3, 3, C, F)``: d/dkernel[dy, dx, c, f] = sum_{b,h,w} x_pad[b, h+dy, w+dx, c] grad[b, h, w, f].

    Patches laid out ``(9 C, B H W)`` make it one plain ``(9C, BHW) @ (BHW, F)`` matmul, which
    measured faster than the same contraction as a convolution or over ``(BHW, 9C)`` patches.
    """
    _, height, width, channels = x.shape
    padded = jnp.pad(x.transpose(3, 0, 1, 2), ((0, 0), (0, 0), (1, 1), (1, 1)))  # (C,B,H+2,W+2)
    patches = jnp.stack(
        [padded[:, :, dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    )  # (9, C, B, H, W)
    grad_kernel = patches.reshape(9 * channels, -1) @ grad.reshape(-1, grad.shape[-1])
    return grad_kernel.reshape(3, 3, channels, -1)


@_kernel_gradient.def_vmap
def _vmap_kernel_gradient(axis_size, in_batched, x, grad):
    """One run at a time: batched, the patches' layout cost a transpose as large as the matmul."""
    x, grad = (
        a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
        for a, batched in zip((x, grad), in_batched, strict=True)
    )
    return jax.lax.map(lambda pair: _kernel_gradient(*pair), (x, grad)), True


def _conv3x3_backward(residuals, grad):
    x, kernel = residuals
    # d/dx: correlation with the spatially flipped kernel, input/output channels swapped
    grad_x = _conv(grad, jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    return grad_x, _kernel_gradient(x, grad)


conv3x3.defvjp(_conv3x3_forward, _conv3x3_backward)


class Conv3x3(nn.Module):
    """A 3x3, stride-1, zero-padded convolution with bias (``conv3x3``); kernel ``(3, 3, C, F)``.

    The orthogonal initialiser treats the kernel as ``(9 C, F)``, as for a dense layer over the
    flattened 3x3 neighbourhood.
    """

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.orthogonal(np.sqrt(2))

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", self.kernel_init, (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return conv3x3(x, kernel) + bias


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
        logits, values = heads(x, w, self.num_actions, self.num_objectives, self.head_features)
        return (
            logits.reshape(*batch_shape, self.num_actions),
            values.reshape(*batch_shape, self.num_objectives),
        )


def heads(
    x: jax.Array, w: jax.Array, num_actions: int, num_objectives: int, features: int
) -> tuple[jax.Array, jax.Array]:
    """The actor and vector-critic heads both networks share, called inside a module's
    compact ``__call__``: the trunk's features ``x (B, F)`` with the raw preference ``w (B, K)``
    concatenated again, then two dense layers each -> ``logits (B, A)``, ``values (B, K)``."""
    ortho = nn.initializers.orthogonal
    x = jnp.concatenate([x, w], axis=-1)
    a = nn.relu(nn.Dense(features, kernel_init=ortho(np.sqrt(2)))(x))
    logits = nn.Dense(num_actions, kernel_init=ortho(0.01))(a)
    v = nn.relu(nn.Dense(features, kernel_init=ortho(np.sqrt(2)))(x))
    values = nn.Dense(num_objectives, kernel_init=ortho(1.0))(v)
    return logits, values


class MLPActorCritic(nn.Module):
    """The same actor and vector critic over vector observations (MO-Gymnasium's ``Box``
    spaces): the observation, scaled to ``[-1, 1]`` by its space's bounds, concatenated with
    the preference, through a dense trunk, then the shared ``heads``.

    Shapes: ``obs (..., D)``, ``preference (..., K)`` -> ``logits (..., A)``, ``values (..., K)``.

    Attributes:
        observation_low, observation_high: ``(D,)`` bounds of the observation space.
        mlp_features: widths of the dense trunk's layers.
    """

    num_actions: int
    num_objectives: int
    observation_low: tuple[float, ...]
    observation_high: tuple[float, ...]
    mlp_features: Sequence[int] = (128, 128)
    head_features: int = 128

    @nn.compact
    def __call__(self, obs: jax.Array, preference: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch_shape = obs.shape[:-1]
        low = jnp.asarray(self.observation_low, jnp.float32)
        span = jnp.maximum(jnp.asarray(self.observation_high, jnp.float32) - low, 1e-6)
        x = 2.0 * (obs.astype(jnp.float32) - low) / span - 1.0
        x = x.reshape(-1, obs.shape[-1])
        w = preference.reshape(-1, preference.shape[-1])
        x = jnp.concatenate([x, w], axis=-1)  # the preference-augmented observation
        for features in self.mlp_features:
            x = nn.relu(nn.Dense(features, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(x))
        logits, values = heads(x, w, self.num_actions, self.num_objectives, self.head_features)
        return (
            logits.reshape(*batch_shape, self.num_actions),
            values.reshape(*batch_shape, self.num_objectives),
        )


HEAD_ROLES = ("actor_hidden", "actor_output", "critic_hidden", "critic_output")


def layer_names(network: ActorCritic | MLPActorCritic) -> dict[str, str]:
    """The parameter-tree name of each dense layer by its role: ``"trunk"`` (the CNN's dense
    layer) or ``"trunk_0"``, ``"trunk_1"``, ... (the MLP's), then the heads' ``HEAD_ROLES``.

    The layers keep flax's automatic names (``Dense_<creation index>``): they are the names
    every checkpoint stores, and flax derives each layer's initialisation key from its name,
    so naming them explicitly would change every seed's initial parameters. Code that edits a
    layer asks this function instead of spelling the automatic name.
    """
    if isinstance(network, MLPActorCritic):
        trunk = {f"trunk_{i}": f"Dense_{i}" for i in range(len(network.mlp_features))}
    else:
        trunk = {"trunk": "Dense_0"}
    first = len(trunk)
    heads = {role: f"Dense_{first + i}" for i, role in enumerate(HEAD_ROLES)}
    return trunk | heads


def init_params(network: nn.Module, key: jax.Array, obs_shape: tuple[int, ...]) -> dict:
    """Initialise parameters for one network (call once per seed, then stack: vmapping the
    orthogonal initialiser was seen to hang under jit)."""
    obs = jnp.zeros((1, *obs_shape), jnp.float32)
    w = jnp.full((1, network.num_objectives), 1.0 / network.num_objectives, jnp.float32)
    return network.init(key, obs, w)


def make_network(config: PPOConfig, env) -> ActorCritic | MLPActorCritic:
    """The network ``config`` describes for ``env``: the CNN actor-critic for grid
    observations ``(H, W, C)``, the MLP one for vector observations ``(D,)`` (whose bounds
    ``env.observation_low/high`` scale the input). ``env`` is a JAX environment or a
    ``HostEnvSpec``: anything with ``observation_shape``, ``num_actions``, ``num_objectives``."""
    if len(env.observation_shape) == 1:
        return MLPActorCritic(
            num_actions=env.num_actions,
            num_objectives=env.num_objectives,
            observation_low=tuple(float(v) for v in env.observation_low),
            observation_high=tuple(float(v) for v in env.observation_high),
            mlp_features=tuple(config.mlp_features),
            head_features=config.head_features,
        )
    return ActorCritic(
        num_actions=env.num_actions,
        num_objectives=env.num_objectives,
        conv_features=tuple(config.conv_features),
        trunk_features=config.trunk_features,
        head_features=config.head_features,
    )
