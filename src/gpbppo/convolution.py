"""What the float32 3x3 convolution (``networks.layers``) and its bf16 form
(``mixed_precision``) share: the channel-major patches of the kernel gradient and the two vmap
rules that keep vmapped training runs off XLA:CPU's slow paths.

Each form keeps its own arithmetic (the bf16 one contracts bf16 operands into float32); only
the layout and the batching, which are the same for both, live here.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def kernel_patches(x: jax.Array) -> jax.Array:
    """``(9 C, B H W)``: the "SAME"-padded 3x3 neighbourhoods of ``x (B, H, W, C)``, row
    ``(dy * 3 + dx) * C + c`` holding ``x_pad[b, h + dy, w + dx, c]``, so the kernel gradient
    ``d/dkernel[dy, dx, c, f] = sum_{b,h,w} x_pad[b, h+dy, w+dx, c] grad[b, h, w, f]`` is one plain
    ``(9C, BHW) @ (BHW, F)`` matmul (measured faster than the same contraction as a
    convolution or over ``(BHW, 9C)`` patches)."""
    _, height, width, channels = x.shape
    padded = jnp.pad(x.transpose(3, 0, 1, 2), ((0, 0), (0, 0), (1, 1), (1, 1)))  # (C,B,H+2,W+2)
    patches = jnp.stack(
        [padded[:, :, dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    )  # (9, C, B, H, W)
    return patches.reshape(9 * channels, -1)


def conv_vmap_rule(conv: Callable[[jax.Array, jax.Array], jax.Array]) -> Callable:
    """The ``custom_vmap`` rule of ``conv(x (B, H, W, C), kernel (3, 3, C, F))``: a batch of
    inputs with one kernel folds into the convolution's own batch dimension; a batch of kernels
    (vmapped training runs) is mapped one kernel at a time.

    Why: vmap's default turns per-run kernels into one grouped convolution, which XLA:CPU runs
    on a slow path (ten vmapped runs trained at 0.3x the speed of the same runs in sequence).
    """

    def rule(axis_size, in_batched, x, kernel):
        x_batched, kernel_batched = in_batched
        if not kernel_batched:
            out = conv(x.reshape(-1, *x.shape[2:]), kernel)
            return out.reshape(axis_size, -1, *out.shape[1:]), True
        if not x_batched:
            x = jnp.broadcast_to(x, (axis_size, *x.shape))
        return jax.lax.map(lambda pair: conv(*pair), (x, kernel)), True

    return rule


def per_run_vmap_rule(fn: Callable[..., jax.Array]) -> Callable:
    """The ``custom_vmap`` rule that maps ``fn`` over the vmapped axis one run at a time (an
    unbatched argument broadcast to every run). Why, for the kernel gradient: batched, the
    patches' layout cost a transpose as large as the matmul."""

    def rule(axis_size, in_batched, *args):
        args = tuple(
            a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
            for a, batched in zip(args, in_batched, strict=True)
        )
        return jax.lax.map(lambda run: fn(*run), args), True

    return rule


__all__ = ["conv_vmap_rule", "kernel_patches", "per_run_vmap_rule"]
