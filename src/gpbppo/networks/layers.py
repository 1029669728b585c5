"""The layers both actor-critics are built of: the 3x3 convolution with its hand-written
gradient and batching rules, the dense layer, FiLM, and the actor and vector-critic heads.

Shapes: ``conv3x3``: ``x (B, H, W, C)``, ``kernel (3, 3, C, F)`` -> ``(B, H, W, F)``; ``heads``:
``x (B, F)``, ``w (B, K)`` -> ``logits (B, A)``, ``values (B, K)``.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from gpbppo import mixed_precision
from gpbppo.convolution import conv_vmap_rule, kernel_patches, per_run_vmap_rule
from gpbppo.mixed_precision import FLOAT32, check_precision

_DIMENSIONS = ("NHWC", "HWIO", "NHWC")


@jax.custom_batching.custom_vmap
def _conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``lax.conv``, stride 1, "SAME" padding, NHWC x HWIO -> NHWC; batched by
    ``convolution.conv_vmap_rule``."""
    return jax.lax.conv_general_dilated(x, kernel, (1, 1), "SAME", dimension_numbers=_DIMENSIONS)


# batched inputs fold into the conv's batch; per-run kernels are mapped (gpbppo.convolution)
_conv.def_vmap(conv_vmap_rule(_conv))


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
    """``(3, 3, C, F)``: d/dkernel of the conv at ``x (B, H, W, C)`` given ``grad (B, H, W, F)``,
    one matmul over ``convolution.kernel_patches``; vmapped one run at a time."""
    channels = x.shape[-1]
    grad_kernel = kernel_patches(x) @ grad.reshape(-1, grad.shape[-1])
    return grad_kernel.reshape(3, 3, channels, -1)


_kernel_gradient.def_vmap(per_run_vmap_rule(_kernel_gradient))


def _conv3x3_backward(residuals, grad):
    x, kernel = residuals
    # d/dx: correlation with the spatially flipped kernel, input/output channels swapped
    grad_x = _conv(grad, jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    return grad_x, _kernel_gradient(x, grad)


conv3x3.defvjp(_conv3x3_forward, _conv3x3_backward)


class Conv3x3(nn.Module):
    """A 3x3, stride-1, zero-padded convolution with bias (``conv3x3``); kernel ``(3, 3, C, F)``.

    The orthogonal initialiser treats the kernel as ``(9 C, F)``, as for a dense layer over the
    flattened 3x3 neighbourhood. ``precision="bf16"`` convolves with bf16 operands and fp32
    accumulation (``mixed_precision.conv3x3``); the parameters are the same either way.
    """

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.orthogonal(np.sqrt(2))
    precision: str = FLOAT32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", self.kernel_init, (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        conv = conv3x3 if check_precision(self.precision) == FLOAT32 else mixed_precision.conv3x3
        return conv(x, kernel) + bias


def dense(
    features: int, kernel_init: nn.initializers.Initializer, precision: str = FLOAT32
) -> nn.Dense:
    """A ``flax.linen.Dense`` layer (created inside a compact ``__call__``, so it keeps flax's
    automatic name ``Dense_<i>``) whose matmul is bf16-operand / fp32-accumulate when
    ``precision="bf16"`` (``mixed_precision.dot_general``); float32 is flax's own Dense."""
    if check_precision(precision) == FLOAT32:
        return nn.Dense(features, kernel_init=kernel_init)
    return nn.Dense(features, kernel_init=kernel_init, dot_general=mixed_precision.dot_general)


def modulate(x: jax.Array, w: jax.Array, name: str) -> jax.Array:
    """FiLM, called inside a compact ``__call__``: ``x * (1 + gamma) + beta`` with ``(gamma,
    beta) = Dense(2F)(w)`` per example; ``x (B, ..., F)``, ``w (B, K)``.

    The layer starts at zero (the identity: the network begins as the thesis' one) and is
    named, so that the other layers keep their automatic names (``layer_names``)."""
    features = x.shape[-1]
    film = nn.Dense(2 * features, kernel_init=nn.initializers.zeros_init(), name=name)(w)
    film = film.reshape(w.shape[0], *([1] * (x.ndim - 2)), 2 * features)
    gamma, beta = film[..., :features], film[..., features:]
    return x * (1.0 + gamma) + beta


def heads(
    x: jax.Array,
    w: jax.Array,
    num_actions: int,
    num_objectives: int,
    features: int,
    precision: str = FLOAT32,
) -> tuple[jax.Array, jax.Array]:
    """The actor and vector-critic heads both networks share, called inside a module's
    compact ``__call__``: the trunk's features ``x (B, F)`` with the raw preference ``w (B, K)``
    concatenated again, then two dense layers each -> ``logits (B, A)``, ``values (B, K)``.
    ``precision``: the dense layers' (``dense``)."""
    ortho = nn.initializers.orthogonal
    x = jnp.concatenate([x, w], axis=-1)
    a = nn.relu(dense(features, ortho(np.sqrt(2)), precision)(x))
    logits = dense(num_actions, ortho(0.01), precision)(a)
    v = nn.relu(dense(features, ortho(np.sqrt(2)), precision)(x))
    values = dense(num_objectives, ortho(1.0), precision)(v)
    return logits, values
