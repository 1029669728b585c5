"""Training throughput of GPB PPO (env steps/s, Table A.1 settings) against the PyTorch peer,
and the achieved FLOP rate against this machine's measured fp32 matmul peak.

Usage: python benchmarks/train_throughput.py [--env gather-2obj gather-3obj] [--updates 40]
           [--no-torch]

For each environment, in one invocation: JAX steps/s (best of 3 timed calls of ``--updates``
updates, compile excluded), the PyTorch reference's steps/s measured the same way (when
``torch`` is installed: ``pip install torch==2.13.0``), their ratio, and XLA's FLOPs per
training step with the GFLOP/s they imply as a fraction of the measured matmul peak.
"""

from __future__ import annotations

import argparse
import time

import jax
from common import (
    best_time,
    machine,
    print_peak,
    torch_peer,
    training_flops_per_step,
)

from gpbppo.ppo import PPO, PPOConfig


def jax_throughput(env_id: str, updates: int, repeats: int = 3) -> tuple[float, float, float]:
    """``(steps/s, seconds of the first call incl. compile, FLOPs per step)``."""
    ppo = PPO.create(PPOConfig(env_id=env_id))
    state = {"runner": ppo.init(jax.random.PRNGKey(0))}

    def call():
        state["runner"], _ = ppo.run(state["runner"], updates)
        jax.block_until_ready(state["runner"].params)

    start = time.perf_counter()
    call()
    compile_s = time.perf_counter() - start
    seconds = best_time(call, repeats)
    flops = training_flops_per_step(ppo, state["runner"])
    return updates * ppo.config.batch_size / seconds, compile_s, flops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    args = parser.parse_args()
    print(machine())
    peak = print_peak()
    torch_ppo = torch_peer(args.no_torch)
    for env_id in args.env:
        sps, compile_s, flops = jax_throughput(env_id, args.updates)
        gflops = sps * flops / 1e9
        line = (
            f"{env_id}: JAX {sps:,.0f} steps/s (first call {compile_s:.1f}s); "
            f"{flops / 1e6:.1f} MFLOP/step -> {gflops:.0f} GFLOP/s = {gflops / peak:.0%} of peak"
        )
        if torch_ppo is not None:
            torch_sps = torch_ppo.train_throughput(env_id, updates=args.updates)
            line += f"; PyTorch {torch_sps:,.0f} steps/s; ratio JAX/PyTorch {sps / torch_sps:.2f}x"
        print(line, flush=True)


if __name__ == "__main__":
    main()
