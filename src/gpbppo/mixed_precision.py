"""Mixed precision for the network (issue 17): bf16 operands, fp32 accumulation and outputs.

The dense matmuls and 3x3 convolutions of ``gpbppo.networks`` can run with their operands cast
to bfloat16 while every product is accumulated, and returned, in float32
(``preferred_element_type=float32``): on CPUs with bf16 matrix units (AMX, AVX-512 BF16) and
on GPUs that is the fast path (issue 17 measured 4-12x fp32's matmul rate on an AMX host);
bf16 in *and* bf16 out is not. On a CPU without them (``benchmarks/common.cpu_features``) bf16
is slower than float32: keep the default there. Nothing else changes precision:
parameters, optimiser state, losses, GAE and every activation between layers stay float32;
only the two operands of each matmul or convolution are cast, at the op.

Both ops carry a custom VJP so that the backward matmuls are bf16-operand / fp32-accumulate
too. Autodiff of a cast-then-multiply would transpose the product with a float32 cotangent
against a bf16 operand: a float32 (slow-path) product whose bf16 result is cast back.

Shapes: ``dense(x (..., D), kernel (D, F)) -> (..., F)``; ``conv3x3(x (B, H, W, C), kernel
(3, 3, C, F)) -> (B, H, W, F)``; both float32 in and out.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gpbppo.choices import check_choice
from gpbppo.convolution import conv_vmap_rule, kernel_patches, per_run_vmap_rule

FLOAT32 = "float32"
BF16 = "bf16"
PRECISIONS = (FLOAT32, BF16)
"""The values of ``PPOConfig.precision`` (and of the networks' ``precision`` attribute)."""

_OPERAND = jnp.bfloat16
_ACCUMULATE = jnp.float32
_DIMENSIONS = ("NHWC", "HWIO", "NHWC")


def check_precision(precision: str, name: str = "precision") -> str:
    """``precision`` if it is one of ``PRECISIONS``, else ``ValueError`` naming ``name``."""
    return check_choice(precision, PRECISIONS, name)


def _bf16(x: jax.Array) -> jax.Array:
    return x.astype(_OPERAND)


def _contract(a: jax.Array, b: jax.Array, a_axes, b_axes) -> jax.Array:
    """``a`` and ``b`` (already bf16) contracted over the given axes, accumulated in fp32."""
    return jax.lax.dot_general(
        a, b, ((tuple(a_axes), tuple(b_axes)), ((), ())), preferred_element_type=_ACCUMULATE
    )


# ------------------------------------------------------------------------------------- dense
def dense(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``x (..., D) @ kernel (D, F) -> (..., F)`` float32, from bf16 operands (forward and
    gradients). Float32 inputs are expected; others are cast to float32 first."""
    return _dense(x.astype(jnp.float32), kernel.astype(jnp.float32))


@jax.custom_vjp
def _dense(x: jax.Array, kernel: jax.Array) -> jax.Array:
    return _contract(_bf16(x), _bf16(kernel), (x.ndim - 1,), (0,))


def _dense_forward(x, kernel):
    x, kernel = _bf16(x), _bf16(kernel)  # the residuals are kept in bf16: half the memory
    return _contract(x, kernel, (x.ndim - 1,), (0,)), (x, kernel)


def _dense_backward(residuals, grad):
    x, kernel = residuals
    grad = _bf16(grad)
    grad_x = _contract(grad, kernel, (grad.ndim - 1,), (1,))  # (..., F) x (D, F) -> (..., D)
    leading = tuple(range(x.ndim - 1))
    grad_kernel = _contract(x, grad, leading, leading)  # (..., D) x (..., F) -> (D, F)
    return grad_x, grad_kernel


_dense.defvjp(_dense_forward, _dense_backward)


def dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """``flax.linen.Dense``'s ``dot_general`` hook: ``dense`` for the one contraction Dense
    asks for (the input's last axis with the kernel's first, no batch axes)."""
    expected = (((lhs.ndim - 1,), (0,)), ((), ()))
    if jax.tree.map(int, dimension_numbers) != expected:
        raise ValueError(f"mixed_precision.dot_general supports only {expected}")
    return dense(lhs, rhs)


# ------------------------------------------------------------------------------ convolution
def conv3x3(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``networks.conv3x3`` with bf16 operands and fp32 accumulation: 3x3, stride 1, "SAME"
    zero padding, ``x (B, H, W, C)``, ``kernel (3, 3, C, F)`` -> ``(B, H, W, F)`` float32.

    The same custom gradient as the float32 op (read ``networks.conv3x3``: autodiff's kernel
    gradient is slow inside ``lax.scan``): the input gradient is a convolution, the kernel
    gradient one matmul over channel-major patches, both bf16 operand / fp32 accumulate.

    Why ``lax.conv`` and not patch matmuls ("im2col", ``(B H W, 9C) @ (9C, F)``) for the
    forward and input-gradient convolutions: measured on this project's 2-core Xeon (AVX-512
    without AVX-512 BF16 or AMX, loaded), batch 128, 8x8 and 10x10, 32 channels, the bf16
    im2col matmul ran at 7-16 GFLOP/s against 20-61 for the bf16 ``lax.conv``: building the
    patches costs more than the matmul saves. (``benchmarks/kernel_floor.py`` prints both.)
    On a CPU without bf16 units XLA converts a bf16 convolution's operands back to fp32 and
    convolves in fp32 (``benchmarks/profile_update.py`` shows the operand types), so there
    the bf16 convolution is the fp32 one plus two casts; the bf16 matmuls stay bf16.
    """
    return _conv3x3(x.astype(jnp.float32), kernel.astype(jnp.float32))


@jax.custom_batching.custom_vmap
def _conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """bf16 ``x`` and ``kernel`` -> the float32 "SAME" convolution; batched by
    ``convolution.conv_vmap_rule``."""
    return jax.lax.conv_general_dilated(
        x,
        kernel,
        (1, 1),
        "SAME",
        dimension_numbers=_DIMENSIONS,
        preferred_element_type=_ACCUMULATE,
    )


_conv.def_vmap(conv_vmap_rule(_conv))  # as networks.layers' conv (gpbppo.convolution)


@jax.custom_batching.custom_vmap
def _kernel_gradient(x: jax.Array, grad: jax.Array) -> jax.Array:
    """``(3, 3, C, F)`` float32 from bf16 ``x (B, H, W, C)`` and ``grad (B, H, W, F)``: one
    bf16 contraction over ``convolution.kernel_patches``; vmapped one run at a time."""
    channels = x.shape[-1]
    grad_kernel = _contract(kernel_patches(x), grad.reshape(-1, grad.shape[-1]), (1,), (0,))
    return grad_kernel.reshape(3, 3, channels, -1)


_kernel_gradient.def_vmap(per_run_vmap_rule(_kernel_gradient))


@jax.custom_vjp
def _conv3x3(x: jax.Array, kernel: jax.Array) -> jax.Array:
    return _conv(_bf16(x), _bf16(kernel))


def _conv3x3_forward(x, kernel):
    x, kernel = _bf16(x), _bf16(kernel)
    return _conv(x, kernel), (x, kernel)


def _conv3x3_backward(residuals, grad):
    x, kernel = residuals
    grad = _bf16(grad)
    # d/dx: correlation with the spatially flipped kernel, input/output channels swapped
    grad_x = _conv(grad, jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    return grad_x, _kernel_gradient(x, grad)


_conv3x3.defvjp(_conv3x3_forward, _conv3x3_backward)


__all__ = ["BF16", "FLOAT32", "PRECISIONS", "check_precision", "conv3x3", "dense", "dot_general"]
