"""Learning at equal steps: the CI learning test's run, with its returns printed (and seeds).

Usage: python benchmarks/learning_check.py [--steps 300000] [--seeds 0 1 2]

GPB PPO on gather-2obj at learning rate 1e-3 (the CI budget), then 500 episodes at [1,0],
[0,1] and [0.5,0.5]. Used to check that a faster trainer still learns as well as before at the
same number of steps (the PyTorch peer's own check is ``peers/torch_ppo.py --check-learning``).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np
from common import machine

from gpbppo.evaluation.rollout import evaluate
from gpbppo.ppo import PPOConfig
from gpbppo.training import train

PREFERENCES = [[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args()
    print(machine())
    for seed in args.seeds:
        start = time.perf_counter()
        policy = train(PPOConfig(total_steps=args.steps, learning_rate=1e-3), seed=seed)
        seconds = time.perf_counter() - start
        returns = evaluate(policy, PREFERENCES, 500, jax.random.PRNGKey(1)).returns.mean(1)
        cells = ", ".join(f"{w}: {r:.2f}" for w, r in zip(PREFERENCES, returns, strict=True))
        print(
            f"seed {seed}: {args.steps:,} steps in {seconds:.0f}s; {cells}; mean {np.mean(returns):.2f}"
        )


if __name__ == "__main__":
    main()
