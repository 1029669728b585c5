"""Training steps/s of the host-side rollout path (MO-Gymnasium envs stepped in Python)
against the compiled JAX rollout, on the same learner and the same environment.

Usage: python benchmarks/host_rollout.py [--env deep-sea-treasure-v0 resource-gathering-v0]
           [--updates 40]

For each environment with a JAX port: GPB PPO (Table A.1 settings, the MLP trunk) trained
``--updates`` updates with ``rollout="jax"`` and with ``rollout="host"`` (MO-Gymnasium's env),
best of 3 timed calls after a warm-up call, and the ratio host / JAX. Also the host path on
``four-room-v0`` and ``minecart-v0``, which have no port.
"""

from __future__ import annotations

import argparse

import jax
from common import best_time, machine

from gpbppo.ppo import PPOConfig, make_trainer


def throughput(env_id: str, rollout: str, updates: int) -> float:
    ppo = make_trainer(PPOConfig(env_id=env_id, rollout=rollout))
    state = {"runner": ppo.init(jax.random.PRNGKey(0))}

    def call():
        state["runner"], _ = ppo.run(state["runner"], updates)
        jax.block_until_ready(state["runner"].params)

    call()  # compile (and, on the host path, create and reset the envs)
    seconds = best_time(call, 3)
    ppo.close()
    return updates * ppo.config.batch_size / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env", nargs="+", default=["deep-sea-treasure-v0", "resource-gathering-v0"]
    )
    parser.add_argument("--host-only", nargs="*", default=["four-room-v0", "minecart-v0"])
    parser.add_argument("--updates", type=int, default=40)
    args = parser.parse_args()
    print(machine())
    for env_id in args.env:
        jax_sps = throughput(env_id, "jax", args.updates)
        host_sps = throughput(env_id, "host", args.updates)
        print(
            f"{env_id}: JAX rollout {jax_sps:,.0f} steps/s, host rollout (MO-Gymnasium) "
            f"{host_sps:,.0f} steps/s, ratio host/JAX {host_sps / jax_sps:.2f}",
            flush=True,
        )
    for env_id in args.host_only:
        print(f"{env_id}: host rollout {throughput(env_id, 'host', args.updates):,.0f} steps/s")


if __name__ == "__main__":
    main()
