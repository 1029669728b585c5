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

from common import compare_training, load_average, machine

# name -> (preset, changes over it); the rollout is the thesis' 32 steps per env
VARIANTS = {
    "16 envs, minibatch 128": ("aligned", {}),
    "32 envs, minibatch 128": ("aligned", {"num_envs": 32, "num_minibatches": 8}),
    "64 envs, minibatch 128": ("aligned", {"num_envs": 64, "num_minibatches": 16}),
    "64 envs, minibatch 512": ("aligned", {"num_envs": 64, "num_minibatches": 4}),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj"])
    parser.add_argument("--steps", type=int, default=8192, help="env steps per timed call")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(machine())
    print(f"load before: {load_average()}")
    compare_training(
        args.env,
        VARIANTS,
        "16 envs, minibatch 128",
        lambda config: max(1, args.steps // config.batch_size),
        args.repeats,
    )
    print(f"load after: {load_average()}")


if __name__ == "__main__":
    main()
