"""Training throughput (environment steps/s) of GPB PPO at Table A.1 settings.

Usage: python benchmarks/train_throughput.py [--env gather-2obj] [--updates 40]
Prints one line per environment: compile time and steady-state steps/s (compile excluded).
"""

from __future__ import annotations

import argparse
import time

import jax

from gpbppo.ppo import PPO, PPOConfig


def measure(env_id: str, updates: int, repeats: int = 3) -> tuple[float, float]:
    ppo = PPO.create(PPOConfig(env_id=env_id))
    runner = ppo.init(jax.random.PRNGKey(0))
    start = time.perf_counter()
    runner, _ = ppo.run(runner, updates)
    jax.block_until_ready(runner.params)
    compile_s = time.perf_counter() - start
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        runner, _ = ppo.run(runner, updates)
        jax.block_until_ready(runner.params)
        best = max(best, updates * ppo.config.batch_size / (time.perf_counter() - start))
    return compile_s, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=40)
    args = parser.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {jax.device_count()} device(s)")
    for env_id in args.env:
        compile_s, sps = measure(env_id, args.updates)
        print(
            f"{env_id}: {sps:,.0f} training steps/s (best of 3 x {args.updates} updates; "
            f"first call incl. compile {compile_s:.1f}s)"
        )


if __name__ == "__main__":
    main()
