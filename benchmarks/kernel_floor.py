"""The floor under one PPO update: its convolutions and matmuls timed alone, at their shapes.

Usage: python benchmarks/kernel_floor.py [--env gather-2obj gather-3obj] [--eval-batch 1024]

Each kernel the update cannot avoid (forward convs and dense layers; the input and kernel
gradients of each; the rollout's batch-``num_envs`` forward passes) is jitted by itself,
outside any loop, and timed best-of-20. Their sum, scaled by how often an update runs each,
bounds the update's time from below for XLA:CPU's kernels on this machine: the figure printed
is the steps/s the trainer would reach if everything else (env steps, sampling, losses, Adam,
layout copies, loop overhead) cost nothing. Compare it with ``train_throughput.py``.

The same for evaluation: one forward pass per episode step at the evaluation batch (1024
episodes side by side, ``gpbppo.evaluation.rollout.evaluate``'s default) bounds the episodes/s
of the preference sweeps; compare it with ``eval_throughput.py``.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from common import best_time, machine

from gpbppo.networks import conv3x3
from gpbppo.ppo import PPO, PPOConfig


def seconds(fn, *args) -> float:
    jitted = jax.jit(fn)
    jax.block_until_ready(jitted(*args))
    return best_time(lambda: jax.block_until_ready(jitted(*args)), repeats=20)


def network_kernels(
    batch: int, shape, conv_features, trunk: int, head: int, k: int, grads: bool, critic=True
):
    """Seconds of the network's heavy kernels at ``batch``: forward, and with ``grads`` the
    input and weight gradients (no input gradient for the first layer). ``critic=False``
    leaves out the critic's hidden layer (evaluation only needs the actor)."""
    key = jax.random.PRNGKey(0)
    height, width, channels = shape
    total = 0.0
    c_in = channels + k  # the preference planes
    for i, c_out in enumerate(conv_features):
        x = jax.random.normal(key, (batch, height, width, c_in))
        kernel = jax.random.normal(key, (3, 3, c_in, c_out))
        g = jax.random.normal(key, (batch, height, width, c_out))
        total += seconds(conv3x3, x, kernel)
        if grads:
            _, vjp = jax.vjp(conv3x3, x, kernel)
            total += seconds(lambda g, vjp=vjp: vjp(g)[1], g)  # kernel gradient
            if i > 0:
                total += seconds(lambda g, vjp=vjp: vjp(g)[0], g)  # input gradient
        c_in = c_out
    dims = [(height * width * c_in, trunk), (trunk + k, head)] + [(trunk + k, head)] * critic
    for m_in, m_out in dims:
        x = jax.random.normal(key, (batch, m_in))
        w = jax.random.normal(key, (m_in, m_out))
        g = jax.random.normal(key, (batch, m_out))
        total += seconds(jnp.dot, x, w)
        if grads:
            total += seconds(lambda x, g: x.T @ g, x, g)  # weight gradient
            total += seconds(lambda g, w: g @ w.T, g, w)  # input gradient
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--eval-batch", type=int, default=1024, help="episodes side by side")
    args = parser.parse_args()
    print(machine())
    for env_id in args.env:
        c = PPOConfig(env_id=env_id)
        env = PPO.create(c).env
        net = (env.observation_shape, c.conv_features, c.trunk_features, c.head_features)
        k = env.num_objectives
        rollout = network_kernels(c.num_envs, *net, k, grads=False)
        values = network_kernels(c.minibatch_size, *net, k, grads=False)
        step = network_kernels(c.minibatch_size, *net, k, grads=True)
        update = (
            c.num_steps * rollout
            + c.num_minibatches * values
            + c.num_epochs * c.num_minibatches * step
        )
        print(
            f"{env_id}: kernels alone {update * 1e3:.0f} ms per update "
            f"(rollout {c.num_steps * rollout * 1e3:.0f}, bootstrap values "
            f"{c.num_minibatches * values * 1e3:.0f}, minibatch steps "
            f"{c.num_epochs * c.num_minibatches * step * 1e3:.0f}) -> at most "
            f"{c.batch_size / update:,.0f} steps/s",
            flush=True,
        )
        batch, horizon = args.eval_batch, int(PPO.create(c).env_params.max_steps)
        forward = network_kernels(batch, *net, k, grads=False, critic=False)
        print(
            f"{env_id}: evaluation forward kernels {forward * 1e3:.1f} ms per step of {batch} "
            f"episodes -> at most {batch / (horizon * forward):,.0f} episodes/s "
            f"({horizon} steps each)",
            flush=True,
        )


if __name__ == "__main__":
    main()
