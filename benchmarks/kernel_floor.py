"""The floor under one PPO update: its convolutions and matmuls timed alone, at their shapes.

Usage: python benchmarks/kernel_floor.py [--env gather-2obj gather-3obj] [--eval-batch 1024]
           [--precisions float32 bf16]

Each kernel the update cannot avoid (forward convs and dense layers; the input and kernel
gradients of each; the rollout's batch-``num_envs`` forward passes) is jitted by itself,
outside any loop, and timed best-of-20. Their sum, scaled by how often an update runs each,
bounds the update's time from below for XLA:CPU's kernels on this machine: the figure printed
is the steps/s the trainer would reach if everything else (env steps, sampling, losses, Adam,
layout copies, loop overhead) cost nothing. Printed beside it, measured in the same
invocation: the FLOP rate the floor implies against the matmul peak of its precision, and the
floor over the PyTorch reference's steps/s (when torch is installed). Compare it with
``train_throughput.py``. With ``bf16`` (``--precisions``), the kernels are those of the bf16
network (``gpbppo.mixed_precision``: bf16 operands, fp32 accumulation; the first convolution
stays float32), against the bf16 peak. The forward convolutions are also timed in both
formulations (``lax.conv`` and im2col matmuls) at both precisions.

The same for evaluation: one forward pass per episode step at the evaluation batch (1024
episodes side by side, ``gpbppo.evaluation.rollout.evaluate``'s default) bounds the episodes/s
of the preference sweeps; compare it with ``eval_throughput.py``.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from common import (
    best_time,
    machine,
    print_peaks,
    torch_peer,
    training_flops_per_step,
)

from gpbppo import mixed_precision
from gpbppo.networks import conv3x3
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.ppo.config import PRECISIONS

# the network's ops at each precision: (first conv, later convs, dense matmul)
OPS = {
    "float32": (conv3x3, conv3x3, jnp.dot),
    "bf16": (conv3x3, mixed_precision.conv3x3, mixed_precision.dense),
}


def seconds(fn, *args) -> float:
    jitted = jax.jit(fn)
    jax.block_until_ready(jitted(*args))
    return best_time(lambda: jax.block_until_ready(jitted(*args)), repeats=20)


def im2col_conv(x: jax.Array, kernel: jax.Array, matmul=jnp.dot) -> jax.Array:
    """The same 3x3 convolution as one matmul over explicit patches ``(B H W, 9 C)``;
    ``matmul=mixed_precision.dense``: in bf16 with fp32 accumulation."""
    batch, height, width, channels = x.shape
    padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    patches = jnp.concatenate(
        [padded[:, dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)], -1
    )
    out = matmul(patches.reshape(-1, 9 * channels), kernel.reshape(9 * channels, -1))
    return out.reshape(batch, height, width, -1)


def formulations(batch: int, shape, conv_features, k: int, precision: str) -> tuple[float, float]:
    """Seconds of the trunk's forward convolutions as ``lax.conv`` and as im2col matmuls, at
    ``precision`` (every layer, the first included)."""
    key = jax.random.PRNGKey(0)
    height, width, channels = shape
    c_in, conv, matmul = channels + k, 0.0, 0.0
    _, conv_op, dense_op = OPS[precision]
    for c_out in conv_features:
        x = jax.random.normal(key, (batch, height, width, c_in))
        kernel = jax.random.normal(key, (3, 3, c_in, c_out))
        conv += seconds(conv_op, x, kernel)
        matmul += seconds(lambda x, kernel: im2col_conv(x, kernel, dense_op), x, kernel)
        c_in = c_out
    return conv, matmul


def network_kernels(
    batch: int,
    shape,
    conv_features,
    trunk: int,
    head: int,
    k: int,
    grads: bool,
    critic=True,
    precision: str = "float32",
):
    """Seconds of the network's heavy kernels at ``batch``: forward, and with ``grads`` the
    input and weight gradients (no input gradient for the first layer). ``critic=False``
    leaves out the critic's hidden layer (evaluation only needs the actor). ``precision``:
    the ops of that network (``OPS``)."""
    key = jax.random.PRNGKey(0)
    height, width, channels = shape
    total = 0.0
    c_in = channels + k  # the preference planes
    first_conv, later_conv, matmul = OPS[precision]
    for i, c_out in enumerate(conv_features):
        x = jax.random.normal(key, (batch, height, width, c_in))
        kernel = jax.random.normal(key, (3, 3, c_in, c_out))
        g = jax.random.normal(key, (batch, height, width, c_out))
        conv = first_conv if i == 0 else later_conv
        total += seconds(conv, x, kernel)
        if grads:
            _, vjp = jax.vjp(conv, x, kernel)
            total += seconds(lambda g, vjp=vjp: vjp(g)[1], g)  # kernel gradient
            if i > 0:
                total += seconds(lambda g, vjp=vjp: vjp(g)[0], g)  # input gradient
        c_in = c_out
    dims = [(height * width * c_in, trunk), (trunk + k, head)] + [(trunk + k, head)] * critic
    for m_in, m_out in dims:
        x = jax.random.normal(key, (batch, m_in))
        w = jax.random.normal(key, (m_in, m_out))
        g = jax.random.normal(key, (batch, m_out))
        total += seconds(matmul, x, w)
        if grads:
            _, vjp = jax.vjp(matmul, x, w)
            total += seconds(lambda g, vjp=vjp: vjp(g)[1], g)  # weight gradient
            total += seconds(lambda g, vjp=vjp: vjp(g)[0], g)  # input gradient
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--eval-batch", type=int, default=1024, help="episodes side by side")
    parser.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS))
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    args = parser.parse_args()
    print(machine())
    peaks = print_peaks()
    torch_ppo = torch_peer(args.no_torch)
    for env_id in args.env:
        c = PPOConfig(env_id=env_id)
        ppo = PPO.create(c)
        env = ppo.env
        net = (env.observation_shape, c.conv_features, c.trunk_features, c.head_features)
        k = env.num_objectives
        flops = training_flops_per_step(ppo, ppo.init(jax.random.PRNGKey(0)))
        torch_sps = torch_ppo.train_throughput(env_id) if torch_ppo is not None else None
        for precision in args.precisions:
            label = f"{env_id} {precision}"
            rollout = network_kernels(c.num_envs, *net, k, grads=False, precision=precision)
            values = network_kernels(c.minibatch_size, *net, k, grads=False, precision=precision)
            step = network_kernels(c.minibatch_size, *net, k, grads=True, precision=precision)
            update = (
                c.num_steps * rollout
                + c.num_minibatches * values
                + c.num_epochs * c.num_minibatches * step
            )
            floor = c.batch_size / update
            print(
                f"{label}: kernels alone {update * 1e3:.0f} ms per update "
                f"(rollout {c.num_steps * rollout * 1e3:.0f}, bootstrap values "
                f"{c.num_minibatches * values * 1e3:.0f}, minibatch steps "
                f"{c.num_epochs * c.num_minibatches * step * 1e3:.0f}) -> at most "
                f"{floor:,.0f} steps/s",
                flush=True,
            )
            line = (
                f"{label}: at the floor, {flops / 1e6:.1f} MFLOP/step x {floor:,.0f} steps/s = "
                f"{floor * flops / 1e9:.0f} GFLOP/s = "
                f"{floor * flops / 1e9 / peaks[precision]:.0%} of the {precision} peak"
            )
            if torch_sps is not None:
                line += (
                    f"; PyTorch reference (fp32) {torch_sps:,.0f} steps/s -> the floor is "
                    f"{floor / torch_sps:.2f}x PyTorch"
                )
            print(line, flush=True)
            conv, matmul = formulations(
                c.minibatch_size, env.observation_shape, c.conv_features, k, precision
            )
            print(
                f"{label}: forward convolutions at batch {c.minibatch_size}: lax.conv "
                f"{conv * 1e3:.2f} ms, im2col matmul {matmul * 1e3:.2f} ms "
                f"({matmul / conv:.2f}x the time of lax.conv)",
                flush=True,
            )
            batch, horizon = args.eval_batch, int(ppo.env_params.max_steps)
            forward = network_kernels(
                batch, *net, k, grads=False, critic=False, precision=precision
            )
            print(
                f"{label}: evaluation forward kernels {forward * 1e3:.1f} ms per step of "
                f"{batch} episodes -> at most {batch / (horizon * forward):,.0f} episodes/s "
                f"({horizon} steps each)",
                flush=True,
            )


if __name__ == "__main__":
    main()
