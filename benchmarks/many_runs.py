"""Ten standard-PPO runs in one compiled program (``PPO.run_many``) against the same ten runs
in sequence (``PPO.run`` each).

Usage: python benchmarks/many_runs.py [--env gather-2obj] [--runs 10] [--updates 20]

Each run fixes its own preference (``--runs`` points spread over the 0.1 grid: standard PPO,
docs/spec.md §3) and its own seed. Prints the environment steps/s of all runs together both ways, their
ratio, and how many programs ``run_many`` compiled. ``run_many`` vmaps the runs on
accelerators and maps them one after another on CPU (``PPO.update_many``).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np
from common import best_time, machine

from gpbppo.ppo import PPO, PPOConfig
from gpbppo.preferences import simplex_grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--updates", type=int, default=20)
    args = parser.parse_args()
    print(machine())
    ppo = PPO.create(PPOConfig(env_id=args.env, preference=(0.5, 0.5)))
    k = ppo.env.num_objectives
    grid = simplex_grid(k, 0.1)
    prefs = grid[np.linspace(0, len(grid) - 1, args.runs).round().astype(int)]
    keys = jax.random.split(jax.random.PRNGKey(0), args.runs)
    steps = args.runs * args.updates * ppo.config.batch_size

    state = {"many": ppo.init_many(keys, prefs)}

    def vmapped():
        state["many"], _ = ppo.run_many(state["many"], args.updates)
        jax.block_until_ready(state["many"].params)

    start = time.perf_counter()
    vmapped()
    first = time.perf_counter() - start
    many_s = best_time(vmapped)

    state["each"] = [ppo.init(key, w) for key, w in zip(keys, prefs, strict=True)]

    def sequential():
        for i, runner in enumerate(state["each"]):
            state["each"][i], _ = ppo.run(runner, args.updates)
        jax.block_until_ready([r.params for r in state["each"]])

    sequential()  # compile
    seq_s = best_time(sequential)
    compiles = ppo._run[1]._cache_size()
    print(
        f"{args.env}, {args.runs} runs x {args.updates} updates: one program {steps / many_s:,.0f} "
        f"steps/s (first call incl. compile {first:.1f}s, {compiles} program compiled); "
        f"sequential {steps / seq_s:,.0f} steps/s; ratio one-program/sequential {seq_s / many_s:.2f}x"
    )


if __name__ == "__main__":
    main()
