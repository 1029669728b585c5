"""Learning parity of bf16 (issue 17): float32 against ``precision="bf16"`` at equal steps, at
several seeds, on gather-2obj and gather-3obj, scored by the paired fraction of the optimum.

Usage: python benchmarks/bf16_parity.py [--env gather-2obj gather-3obj] [--steps 300000]
           [--seeds 0 1 2] [--episodes 50] [--learning-rate 1e-3] [--out parity.json]

Each (environment, precision, seed) trains one GPB PPO run of ``--steps`` environment steps
(the Table A.1 config, except ``--learning-rate``: the CI learning check's 1e-3 learns within
a short budget), then plays ``--episodes`` episodes at each of the thesis' selected
preferences (docs/spec.md §4.2) in its own precision. Every run plays the same layouts (one
evaluation key), so one exact optimum per environment (``gpbppo.evaluation.optimum``) pairs
with all of them: a run's score is the paired fraction of the optimum over all its episodes
(``gpbppo.evaluation.paired``; the ratio of its mean return to the optimum's mean). Printed
per seed and as mean and spread (sample std over seeds) per precision, with the verdict the
issue asks for: bf16's mean within the float32 seeds' spread of the float32 mean.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from common import machine

from gpbppo.evaluation.paired import evaluation_optimum, paired_fraction
from gpbppo.evaluation.rollout import evaluate
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.config import PRECISIONS
from gpbppo.preferences import SELECTED_PREFERENCES
from gpbppo.training import train

EVALUATION_KEY = 20_240  # one key for every run: the same layouts, one optimum


def score(results, optimum) -> tuple[float, float, dict]:
    """``(paired fraction of the optimum over all episodes, its standard error or None,
    per-preference mean returns)`` of one run's evaluation ``results``; ``optimum`` is that of its layouts."""
    pooled = paired_fraction(results.returns.reshape(-1), optimum.returns.reshape(-1))
    means = {
        str([round(float(v), 6) for v in w]): float(r)
        for w, r in zip(results.preferences, results.returns.mean(1), strict=True)
    }
    return float(pooled.fraction[0]), _number(pooled.std_error[0]), means


def _number(value) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    value = float(value)
    return value if np.isfinite(value) else None


def summarise(fractions: list[float]) -> dict:
    """Mean, spread (sample std; None for one seed), min and max of the seeds' fractions."""
    values = np.asarray(fractions, np.float64)
    spread = float(values.std(ddof=1)) if len(values) > 1 else None
    return {
        "mean": float(values.mean()),
        "spread": spread,
        "min": float(values.min()),
        "max": float(values.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=50, help="per selected preference")
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS))
    parser.add_argument("--out", type=Path, default=None, help="write the table as JSON here")
    args = parser.parse_args()
    if len(args.seeds) < 3:
        print(f"note: {len(args.seeds)} seed(s); issue 17's parity check asks for at least 3")
    print(machine())
    report = {
        "steps": args.steps,
        "seeds": args.seeds,
        "episodes_per_preference": args.episodes,
        "learning_rate": args.learning_rate,
        "machine": machine(),
        "environments": {},
    }
    for env_id in args.env:
        runs: dict[str, list[dict]] = {precision: [] for precision in args.precisions}
        optimum = None
        for seed in args.seeds:
            for precision in args.precisions:
                config = PPOConfig(
                    env_id=env_id,
                    total_steps=args.steps,
                    learning_rate=args.learning_rate,
                    precision=precision,
                )
                start = time.perf_counter()
                policy = train(config, seed=seed, progress=False)
                seconds = time.perf_counter() - start
                preferences = np.asarray(SELECTED_PREFERENCES[policy.num_objectives], np.float32)
                key = jax.random.PRNGKey(EVALUATION_KEY)
                results = evaluate(policy, preferences, args.episodes, key)
                if optimum is None:  # the layouts are the same for every run: computed once
                    optimum = evaluation_optimum(policy, results, key)
                fraction, se, means = score(results, optimum)
                runs[precision].append(
                    {
                        "seed": seed,
                        "fraction_of_optimum": fraction,
                        "std_error": se,
                        "train_seconds": seconds,
                        "return_means": means,
                    }
                )
                error = "n/a" if se is None else f"{se:.3f}"
                print(
                    f"{env_id} {precision} seed {seed}: paired fraction of the optimum "
                    f"{fraction:.3f} +- {error} (trained {args.steps:,} steps in {seconds:.0f}s)",
                    flush=True,
                )
        summary = {p: summarise([r["fraction_of_optimum"] for r in rs]) for p, rs in runs.items()}
        for precision, s in summary.items():
            spread = "n/a" if s["spread"] is None else f"{s['spread']:.3f}"
            print(
                f"{env_id} {precision}: mean {s['mean']:.3f}, spread (std over "
                f"{len(args.seeds)} seeds) {spread}, range {s['min']:.3f}-{s['max']:.3f}"
            )
        entry = {"runs": runs, "summary": summary}
        if "float32" in summary and "bf16" in summary and summary["float32"]["spread"] is not None:
            reference, candidate = summary["float32"], summary["bf16"]
            difference = candidate["mean"] - reference["mean"]
            within = bool(abs(difference) <= reference["spread"])
            entry["bf16_minus_float32"] = difference
            entry["within_float32_spread"] = within
            print(
                f"{env_id}: bf16 - float32 = {difference:+.3f}; float32 spread "
                f"{reference['spread']:.3f} -> {'within' if within else 'OUTSIDE'} the spread",
                flush=True,
            )
        report["environments"][env_id] = entry
    if args.out is not None:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
