"""Where in an episode does a policy lose its points against the exact optimum?

    python scripts/step_regret.py RUN_OR_CHECKPOINT [...] [--preference 0.7,0.3 ...]
        [--episodes 1000] [--greedy] [--figure PATH]

Each step's regret (``gpbppo.evaluation.regret``): the optimum of the state it started from,
less what it collected and the optimum of the state it reached, so 0 wherever some optimal plan
stays open; an episode's regrets sum to its gap to the optimum. The table gives per model and
preference the paired % of the optimum, the share of episodes played optimally, the steps per
episode that gave something away and what each gave on average, and the share of the gap
opened in each quarter of the episode. ``--figure`` draws the mean regret by step. The
episodes are ``gpbppo evaluate --seed 0``'s at the same preferences in the same order.

Why a script, not a command: a diagnostic of the gathering grids used to choose the ablation's
arms (docs/results/ablation/routing.md), as ``scripts/route_excess.py`` is.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from gpbppo.evaluation.regret import regrets_of_policy
from gpbppo.policy import load_policy
from gpbppo.preferences import format_preference, parse_preference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="run directories or checkpoint files")
    parser.add_argument("--preference", action="append", type=parse_preference)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--greedy", action="store_true", help="most likely actions")
    parser.add_argument("--figure", help="the mean regret by step, one line per preference")
    args = parser.parse_args()
    preferences = args.preference or [parse_preference(w) for w in ("1,0", "0.7,0.3", "0.5,0.5")]
    header = (
        "| model | preference | % optimum | optimal episodes | steps giving away / episode "
        "| regret per such step | share of the gap by quarter of the episode |"
    )
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    curves = {}
    for path in args.models:
        policy = load_policy(path)
        for index, w in enumerate(preferences):
            found = regrets_of_policy(
                policy, w, args.episodes, jax.random.PRNGKey(0), args.greedy, index
            )
            s = found.summary()
            shares = " / ".join(f"{100 * x:.0f}" for x in s["gap_share_by_span"])
            spans = "-".join(str(n) for n in s["span_steps"])
            print(
                f"| {path} | {format_preference(w)} | {100 * s['fraction_of_optimum']:.1f} "
                f"| {100 * s['optimal_episodes']:.1f}% | {s['lossy_steps']:.2f} "
                f"| {s['regret_per_lossy_step']:.3f} | {shares}% (steps {spans}) |"
            )
            curves[(path, format_preference(w))] = found.by_step()
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        for (path, w), curve in curves.items():
            label = w if len(args.models) == 1 else f"{path} {w}"
            ax.plot(np.arange(1, len(curve) + 1), curve, marker="o", ms=3, label=label)
        ax.set_xlabel("step of the episode")
        ax.set_ylabel("mean regret (return given away)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=150)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
