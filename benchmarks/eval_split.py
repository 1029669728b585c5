"""The evaluation sweep split over 2 local Ray workers against 1 (issue 7).

Usage: python benchmarks/eval_split.py [--env gather-3obj] [--episodes 2] [--run RUN]

Evaluates the 0.01 grid (5151 preferences for ``gather-3obj``) with
``gpbppo.scale.study.evaluate_in_blocks`` on an embedded Ray instance with 2 CPUs: one task
holding both CPUs (XLA's thread pool over both cores) against two tasks of one CPU each (one
thread each). Each configuration runs twice, in fresh work directories: the first run starts
the workers and compiles; the second is the figure. Prints episodes/s of each, the ratio, and
the in-process ``evaluate`` for reference; the results of all three are checked equal.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from common import machine

from gpbppo.evaluation.rollout import evaluate
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.preferences import evaluation_grid
from gpbppo.scale.runner import make_backend
from gpbppo.scale.study import evaluate_in_blocks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="gather-3obj")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per preference")
    parser.add_argument("--run", default=None, help="checkpoint (default: a fresh network)")
    args = parser.parse_args()
    print(machine())
    tmp = Path(tempfile.mkdtemp(prefix="eval-split-"))
    run = args.run
    if run is None:  # throughput does not depend on the weights: a run of one update
        from gpbppo.training import train

        config = PPOConfig(env_id=args.env, total_steps=512)
        train(config, out=tmp / "run", progress=False)
        run = tmp / "run"
    policy = load_policy(run)
    grid = evaluation_grid(policy.num_objectives)
    episodes = len(grid) * args.episodes
    key = jax.random.PRNGKey(0)

    evaluate(policy, grid[:8], args.episodes, key)  # compile
    start = time.perf_counter()
    reference = evaluate(policy, grid, args.episodes, key)
    local = time.perf_counter() - start
    print(f"in process: {episodes:,} episodes in {local:.1f} s -> {episodes / local:,.0f} ep/s")

    import ray

    figures = {}
    for workers in (1, 2):
        backend = make_backend("ray", num_cpus=2, cpus_per_task=2 / workers, retries=0)
        for attempt in ("cold", "warm"):
            start = time.perf_counter()
            results = evaluate_in_blocks(
                run, grid, args.episodes, 0, workers, tmp / f"w{workers}-{attempt}", backend
            )
            seconds = time.perf_counter() - start
            np.testing.assert_array_equal(results.objective_rewards, reference.objective_rewards)
            print(
                f"{workers} worker(s) x {2 // workers} CPU, {attempt}: {seconds:.1f} s -> "
                f"{episodes / seconds:,.0f} ep/s",
                flush=True,
            )
        figures[workers] = episodes / seconds
        ray.shutdown()
    print(
        f"{args.env} {len(grid)} preferences x {args.episodes}: 2 workers {figures[2]:,.0f} ep/s"
        f" vs 1 worker {figures[1]:,.0f} ep/s -> ratio {figures[2] / figures[1]:.2f}x "
        f"(in process {episodes / local:,.0f} ep/s); results identical"
    )


if __name__ == "__main__":
    main()
