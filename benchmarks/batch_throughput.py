"""Training throughput of the ``aligned`` preset against its number of parallel environments:
env steps/s at ``num_envs`` 16 (the thesis' Table A.1), 32 and 64, with minibatches of the
thesis' 128 samples (so each sample gets the same gradient steps), and at 64 with minibatches
of 512 (the thesis' four per update), each with its ratio to 16 in the same invocation.

Usage: python benchmarks/batch_throughput.py [--env gather-2obj] [--steps 8192] [--repeats 2]

Why: a 2-core CPU runs the egocentric trunk on batches of 16 observations per rollout step and
128 per minibatch; wider batches may use the cores better, which would let the ablation's
"number of parallel envs" arm (issue 15) buy more steps in the same hours. Each figure is the
best of ``--repeats`` timed calls of ``--steps`` env steps (whole updates), compilation
excluded.
"""

from __future__ import annotations

import argparse

from common import load_average, machine, training_throughput

from gpbppo.ppo import PPOConfig

# name -> (num_envs, num_minibatches); the rollout is the thesis' 32 steps per env
VARIANTS = {
    "16 envs, minibatch 128": (16, 4),
    "32 envs, minibatch 128": (32, 8),
    "64 envs, minibatch 128": (64, 16),
    "64 envs, minibatch 512": (64, 4),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj"])
    parser.add_argument("--steps", type=int, default=8192, help="env steps per timed call")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(machine())
    print(f"load before: {load_average()}")
    for env_id in args.env:
        rates = {}
        for name, (num_envs, num_minibatches) in VARIANTS.items():
            config = PPOConfig.from_preset(
                "aligned", env_id=env_id, num_envs=num_envs, num_minibatches=num_minibatches
            )
            updates = max(1, args.steps // config.batch_size)
            sps, compile_s, _ = training_throughput(config, updates, args.repeats)
            rates[name] = sps
            print(
                f"{env_id} {name}: {sps:,.0f} steps/s ({updates} updates of "
                f"{config.batch_size}; first call {compile_s:.1f}s)",
                flush=True,
            )
        base = rates["16 envs, minibatch 128"]
        print(
            f"  {env_id} ratio to 16 envs: "
            + "; ".join(f"{name} {sps / base:.2f}x" for name, sps in rates.items()),
            flush=True,
        )
    print(f"load after: {load_average()}")


if __name__ == "__main__":
    main()
