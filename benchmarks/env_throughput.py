"""Environment-only throughput (steps/s) at 4096 parallel envs: JAX (jit + vmap + scan)
against the vectorised NumPy twin used by the PyTorch peer.

Usage: python benchmarks/env_throughput.py [--envs 4096] [--steps 100]

Uniformly random actions, auto-reset on truncation, observations materialised every step.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import best_time, import_peers, machine

from gpbppo import make


def jax_steps(env_id: str, num_envs: int, steps: int) -> float:
    env, params = make(env_id)
    step = env.step_autoreset_batch

    @jax.jit
    def rollout(key, state):
        def body(carry, key):
            state, total = carry
            act_key, step_key = jax.random.split(key)
            actions = jax.random.randint(act_key, (num_envs,), 0, env.num_actions)
            obs, state, reward, _, _, _ = step(
                jax.random.split(step_key, num_envs), state, actions, params
            )
            # consume obs and reward so neither is dead code
            return (state, total + reward.sum() + obs[:, 0, 0, 1].sum()), None

        (state, total), _ = jax.lax.scan(body, (state, jnp.zeros(())), jax.random.split(key, steps))
        return state, total

    _, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.PRNGKey(0), num_envs), params
    )
    holder = {"state": state}

    def call():
        holder["state"], total = rollout(jax.random.PRNGKey(1), holder["state"])
        total.block_until_ready()

    call()
    return num_envs * steps / best_time(call)


def numpy_steps(env_id: str, num_envs: int, steps: int) -> float:
    import_peers()
    from numpy_gathering import NumpyGathering

    envs = NumpyGathering(env_id, num_envs, seed=0)
    envs.reset()
    rng = np.random.default_rng(1)

    def call():
        for _ in range(steps):
            envs.step(rng.integers(0, envs.num_actions, num_envs))

    call()
    return num_envs * steps / best_time(call)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--envs", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    print(machine())
    for env_id in args.env:
        fast = jax_steps(env_id, args.envs, args.steps)
        slow = numpy_steps(env_id, args.envs, args.steps)
        print(
            f"{env_id}, {args.envs} envs: JAX {fast:,.0f} steps/s; NumPy {slow:,.0f} steps/s; "
            f"ratio {fast / slow:.1f}x",
            flush=True,
        )


if __name__ == "__main__":
    main()
