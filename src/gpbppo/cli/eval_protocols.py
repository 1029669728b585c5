"""``gpbppo eval PROTOCOL``: the thesis' five protocols (docs/spec.md §4), preference inference
and a run's learning curve, as a table: each protocol's help, default episodes, own arguments
and runner.

A runner takes the parsed arguments, a loader of gathering policies and the results directory,
runs the protocol of ``gpbppo.experiments`` and prints its summary; the results files are the
protocol's own.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from gpbppo.cli.common import (
    MAX_EPISODES,
    MAX_GRID_EPISODES,
    ROLLOUT_IMPROVEMENT_HELP,
    add_symmetry_argument,
    episodes,
    gathering_policy,
    integer,
    seed,
)


@dataclass(frozen=True)
class Argument:
    """One ``add_argument`` call: its names and keyword arguments."""

    names: tuple[str, ...]
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Protocol:
    """A ``gpbppo eval`` subcommand: ``run(args, load_policy, out)`` does the work."""

    help: str
    episodes: int
    arguments: tuple[Argument, ...]
    run: Callable[[argparse.Namespace, Callable, Path], None]


RUN = Argument(("run",), {"help": "GPB PPO run directory or checkpoint"})
PPO = Argument(
    ("--ppo",),
    {
        "action": "append",
        "default": None,
        "metavar": "RUN",
        "help": "standard PPO run (repeatable; keyed by its preference)",
    },
)
MODEL = Argument(
    ("--model",),
    {
        "action": "append",
        "required": True,
        "metavar": "NAME=RUN",
        "help": "a model to compare, e.g. float=runs/gpb (repeatable)",
    },
)
LOOKAHEAD = Argument(
    ("--lookahead",),
    {
        "type": integer(1, 1000),
        "nargs": "+",
        "default": [1, 5, 10, 15],
        "help": "look-ahead lengths L",
    },
)
ROLLOUTS = Argument(("--rollouts",), {"type": integer(1, 100), "default": 5, "help": "rollouts M"})
RUN_DIR = Argument(("run",), {"help": "run directory (its checkpoints: train --keep-every)"})
CURVE_PREFERENCE = Argument(
    ("--preference",),
    {
        "action": "append",
        "default": None,
        "metavar": "W1,W2,...",
        "help": "preference such as 0.7,0.3 (repeatable; default: the selected preferences)",
    },
)
GREEDY = Argument(("--greedy",), {"action": "store_true", "help": "take the most likely action"})
ROLLOUT_IMPROVEMENT = Argument(
    ("--rollout-improvement",), {"action": "store_true", "help": ROLLOUT_IMPROVEMENT_HELP}
)
COUNTS = Argument(
    ("--counts",),
    {
        "type": integer(1, MAX_GRID_EPISODES),
        "nargs": "+",
        "default": [1, 2, 5, 10, 50],
        "help": "numbers of demonstration episodes to infer from",
    },
)


def _baselines(runs: list[str] | None, gpb, symmetry: str | None = None) -> dict | None:
    """``--ppo`` runs keyed by their fixed preference, averaged over ``symmetry`` where given
    (``--symmetry`` applies to every run a protocol loads); refuses a GPB PPO run and a run of
    another number of objectives than the GPB run ``gpb``'s (a policy)."""
    if not runs:
        return None
    out = {}
    for run in runs:
        policy = gathering_policy(run, "--ppo", symmetry)
        if policy.config.preference is None:
            raise ValueError(f"--ppo {run} is a GPB PPO run; standard PPO runs have --preference")
        if policy.num_objectives != gpb.num_objectives:
            raise ValueError(
                f"--ppo {run} has {policy.num_objectives} objectives but the GPB PPO run has "
                f"{gpb.num_objectives}: compare runs of one environment"
            )
        out[tuple(policy.config.preference)] = policy
    return out


def run_front(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments import protocols

    summary = protocols.front(load(args.run), out, args.episodes, args.seed, progress=True)
    print(
        f"hypervolume {summary['hypervolume']:.3f} (reference {summary['reference_point']}),"
        f" expected utility {summary['expected_utility']:.3f}, sparsity "
        f"{summary['sparsity']:.4f}, cardinality {summary['cardinality']}"
    )


def run_compare(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments import protocols
    from gpbppo.preferences import format_preference

    gpb = load(args.run)
    rows = protocols.compare(
        gpb,
        _baselines(args.ppo, gpb, args.symmetry),
        out,
        args.episodes,
        args.seed,
        greedy=args.greedy,
        rollout_improvement=args.rollout_improvement,
    )
    print(
        (
            "each method's greedy policy improved by one step of rollout; "
            if args.rollout_improvement
            else "greedy actions; "
            if args.greedy
            else ""
        )
        + "optimum: the exact optimum of each method's own episodes (docs/spec.md §5.3); "
        "% of it: paired, ± its standard error"
    )
    for r in rows:
        paired = ""
        if r.get("fraction_of_optimum") is not None:
            se = r["fraction_of_optimum_se"]
            paired = (
                f", optimum {r['optimum_mean']:.2f}, {100 * r['fraction_of_optimum']:.1f}"
                + ("" if se is None else f" ± {100 * se:.1f}")
                + "% of it, items "
                + " ".join(f"{v:.2f}" for v in r["items_mean"])
            )
        print(
            f"{format_preference(r['preference']):<16} {r['method']:<4} "
            f"{r['return_mean']:.2f} ± {r['return_std']:.2f}{paired}"
        )


def run_granularity(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments import protocols

    models = {}
    for item in args.model:
        name, sep, run = item.partition("=")
        if not sep:
            raise ValueError(f"--model takes NAME=RUN (e.g. float=runs/gpb), got {item!r}")
        models[name] = load(run)
    summary = protocols.granularity(models, out, args.episodes, args.seed, progress=True)
    for name, d in summary["descriptives"].items():
        print(
            f"{name:<8} N={d['N']} mean {d['mean']:.3f} std {d['std']:.3f} "
            f"min {d['min']:.3f} max {d['max']:.3f}"
        )
    for c in summary["comparisons"]:
        print(
            f"{c['A']} - {c['B']}: {c['mean_difference']:+.4f} "
            f"[{c['ci_low']:.4f}, {c['ci_high']:.4f}], p(Holm) {c['p_holm']:.3g}"
        )


def run_time_shift(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments import protocols

    gpb = load(args.run)
    protocols.time_shift(
        gpb, _baselines(args.ppo, gpb, args.symmetry), out, args.episodes, args.seed
    )


def run_region_shift(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments import protocols

    rows = protocols.region_shift(
        load(args.run), out, tuple(args.lookahead), args.rollouts, args.episodes, args.seed
    )
    for r in rows:
        print(
            f"L={r['L']:<3} return {r['return_mean']:.2f} ± {r['return_std']:.2f}, "
            f"transitions {r['transitions']:.1f}, distinct preferences "
            f"{r['distinct_preferences']}"
        )


def run_infer(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments.inference import inference
    from gpbppo.preferences import format_preference

    gpb = load(args.run)
    rows = inference(
        gpb,
        _baselines(args.ppo, gpb, args.symmetry),
        out,
        counts=tuple(args.counts),
        episodes=args.episodes,
        seed=args.seed,
        progress=True,
    )
    for r in rows:
        print(
            f"{r['source']:<4} {format_preference(r['preference']):<18} {r['demos']:>3} "
            f"episodes: error {r['error_mean']:.3f} ± {r['error_se']:.3f}"
        )


def run_curve(args: argparse.Namespace, load: Callable, out: Path) -> None:
    from gpbppo.experiments.curve import curve_summary, learning_curve
    from gpbppo.preferences import format_preference, parse_preference

    first = load(args.run)  # one line for a run that is not a gathering grid's
    prefs = None
    if args.preference:
        prefs = [parse_preference(p, first.num_objectives) for p in args.preference]
    rows = learning_curve(
        args.run,
        out,
        prefs,
        args.episodes,
        args.seed,
        args.greedy,
        progress=True,
        symmetry=args.symmetry,
        rollout_improvement=args.rollout_improvement,
    )
    print("paired % of the exact optimum of the same episodes at each checkpoint")
    for point in curve_summary(rows):
        mean, worst = point["mean_fraction"], point["worst_fraction"]
        if mean is None:
            print(f"step {point['step']:>12,}: no optimum defined")
            continue
        print(
            f"step {point['step']:>12,}: mean {100 * mean:.1f}%, worst {100 * worst:.1f}% "
            f"at {format_preference(point['worst_preference'])}"
        )


PROTOCOLS: dict[str, Protocol] = {
    "front": Protocol(
        "Pareto front over the 0.01 grid + hypervolume, EU, sparsity", 100, (RUN,), run_front
    ),
    "compare": Protocol(
        "GPB PPO vs standard PPO at the selected preferences",
        1000,
        (RUN, PPO, GREEDY, ROLLOUT_IMPROVEMENT),
        run_compare,
    ),
    "granularity": Protocol(
        "models trained with different sampling granularities", 100, (MODEL,), run_granularity
    ),
    "time-shift": Protocol(
        "preference changing every P steps inside an episode", 200, (RUN, PPO), run_time_shift
    ),
    "region-shift": Protocol(
        "region preferences with look-ahead rollouts",
        200,
        (RUN, LOOKAHEAD, ROLLOUTS),
        run_region_shift,
    ),
    "curve": Protocol(
        "learning curve: the paired fraction of the optimum at each checkpoint a run kept",
        1000,
        (RUN_DIR, CURVE_PREFERENCE, GREEDY, ROLLOUT_IMPROVEMENT),
        run_curve,
    ),
    "infer": Protocol(
        "preference inference error against the number of demonstrations",
        50,
        (RUN, PPO, COUNTS),
        run_infer,
    ),
}


def cmd_eval(args: argparse.Namespace) -> int:
    def load(path):
        return gathering_policy(path, f"gpbppo eval {args.protocol}", args.symmetry)

    out = Path(args.out)
    # not created here: the results writers create it with their first file, so a bad run
    # or argument (refused while loading) leaves no empty --out behind
    PROTOCOLS[args.protocol].run(args, load, out)
    print(f"results written to {out}")
    return 0


def add_parser(sub) -> None:
    """Add ``eval`` and one subcommand per entry of ``PROTOCOLS``."""
    ev = sub.add_parser(
        "eval",
        help="run one evaluation protocol (the thesis' five of docs/spec.md §4, preference "
        "inference, or a run's learning curve)",
        description="Run one of the five evaluation protocols of the thesis, the preference-"
        "inference study, or a run's learning curve in the paired fraction of the optimum; "
        "results files (CSV + JSON) go to --out.",
    )
    protocols = ev.add_subparsers(dest="protocol", required=True, metavar="PROTOCOL")
    for name, spec in PROTOCOLS.items():
        p = protocols.add_parser(name, help=spec.help, description=spec.help)
        for argument in spec.arguments:
            p.add_argument(*argument.names, **argument.options)
        # the grid protocols play every preference of the 0.01 grid (5151 for 3 objectives)
        limit = MAX_GRID_EPISODES if name in ("front", "granularity") else MAX_EPISODES
        p.add_argument("--episodes", type=episodes(limit), default=spec.episodes)
        p.add_argument("--seed", type=seed, default=0)
        p.add_argument("--out", required=True, help="results directory")
        add_symmetry_argument(p)
        p.set_defaults(func=cmd_eval)
