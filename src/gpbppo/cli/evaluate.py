"""``gpbppo evaluate`` and ``gpbppo play``: a trained run's return at chosen preferences, and
one episode drawn in the terminal."""

from __future__ import annotations

import argparse
import json
import time

from gpbppo.cli.common import gathering_policy, nonnegative_int, positive_int


def evaluation_rows(policy, prefs, episodes: int, seed: int, greedy: bool, progress: bool):
    """``evaluate(...).summary()`` with each preference's ceiling, the fraction of it reached
    and the thesis' GPB PPO figure (``None`` where there is none)."""
    import jax

    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.reference import ceiling, thesis_gpb

    results = evaluate(
        policy, prefs, episodes, jax.random.PRNGKey(seed), greedy=greedy, progress=progress
    )
    rows = results.summary()
    for row in rows:
        bound = ceiling(policy.env_id, row["preference"])
        row["ceiling"] = bound
        row["fraction_of_ceiling"] = None if bound is None else row["return_mean"] / bound
        thesis = thesis_gpb(policy.env_id, row["preference"])
        row["thesis_gpb"] = None if thesis is None else thesis[1]
    return rows


def print_table(rows: list[dict]) -> None:
    """``evaluation_rows`` as a table: one line per preference."""
    from gpbppo.preferences import format_preference

    print(
        f"{'preference':<16} {'return':>14} {'objectives':>22} {'ceiling':>8} "
        f"{'% ceil':>7} {'thesis':>7}"
    )
    for row in rows:
        objectives = " ".join(f"{m:.2f}" for m in row["objective_means"])
        bound = f"{row['ceiling']:.2f}" if row["ceiling"] else "-"
        frac = f"{100 * row['fraction_of_ceiling']:.1f}" if row["ceiling"] else "-"
        thesis = f"{row['thesis_gpb']:.2f}" if row["thesis_gpb"] else "-"
        ret = f"{row['return_mean']:.2f} ± {row['return_std']:.2f}"
        print(
            f"{format_preference(row['preference']):<16} {ret:>14} {objectives:>22} "
            f"{bound:>8} {frac:>7} {thesis:>7}"
        )


def cmd_evaluate(args: argparse.Namespace) -> int:
    from gpbppo.envs.registry import is_gathering
    from gpbppo.policy import load_policy
    from gpbppo.preferences import SELECTED_PREFERENCES, parse_preference

    policy = load_policy(args.run)
    if not is_gathering(policy.env_id):
        return _evaluate_mo(args, policy)
    args.episodes = args.episodes or 1000
    k = policy.num_objectives
    if args.preference:
        prefs = [parse_preference(p, k) for p in args.preference]
    else:
        prefs = list(SELECTED_PREFERENCES[k]) if k in SELECTED_PREFERENCES else None
        if prefs is None:
            raise ValueError("give --preference for an environment without selected preferences")
    rows = evaluation_rows(
        policy, prefs, args.episodes, args.seed, args.greedy, progress=not args.json
    )
    if args.json:
        print(
            json.dumps(
                {
                    "run": str(args.run),
                    "env_id": policy.env_id,
                    "seed": args.seed,
                    "greedy": args.greedy,
                    "results": rows,
                },
                indent=2,
            )
        )
    else:
        print(
            f"{policy.env_id}, {args.episodes} episodes per preference"
            f"{' (greedy)' if args.greedy else ''}"
        )
        print_table(rows)
    return 0


def _evaluate_mo(args: argparse.Namespace, policy) -> int:
    """MORL-Baselines' protocol on a MO-Gymnasium environment: the front, HV and EUM."""
    import numpy as np

    from gpbppo.evaluation.mo import (
        equally_spaced_preferences,
        evaluate_front,
        known_front,
        reference_point,
    )
    from gpbppo.preferences import format_preference, parse_preference

    k = policy.num_objectives
    if args.preference:
        preferences = np.stack([parse_preference(p, k) for p in args.preference])
    else:
        preferences = equally_spaced_preferences(k, args.weights)
    if args.ref_point is not None:
        reference = np.array([float(v) for v in args.ref_point.split(",")])
        if reference.shape != (k,):
            raise ValueError(f"--ref-point needs {k} values, got {args.ref_point!r}")
    else:
        reference = reference_point(policy.env_id)
    front = evaluate_front(
        policy, preferences, args.episodes or 5, args.gamma, args.seed, progress=not args.json
    )
    metrics = front.metrics(reference, known_front(policy.env_id, args.gamma))
    if args.json:
        print(
            json.dumps(
                {
                    "run": str(args.run),
                    "env_id": policy.env_id,
                    "gamma": args.gamma,
                    "episodes": front.episodes,
                    "reference_point": reference.tolist(),
                    "metrics": metrics,
                    "weights": front.preferences.tolist(),
                    "returns": front.objective_returns.tolist(),
                    "discounted_returns": front.discounted_objective_returns.tolist(),
                },
                indent=2,
            )
        )
        return 0
    print(
        f"{policy.env_id}: {len(preferences)} weights x {front.episodes} greedy episodes, "
        f"gamma {args.gamma}, reference point {format_preference(reference)}"
    )
    for name, value in metrics.items():
        print(f"  {name:<28} {value:.4f}")
    points = np.unique(front.discounted_objective_returns.round(4), axis=0)
    print(f"  distinct discounted returns ({len(points)}):")
    for point in points:
        print("   ", " ".join(f"{v:8.3f}" for v in point))
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from gpbppo.play import play_episode, save_gif
    from gpbppo.preferences import format_preference, parse_preference

    policy = gathering_policy(args.run, "gpbppo play")
    preference = parse_preference(args.preference, policy.num_objectives)
    episode = play_episode(policy, preference, seed=args.seed, greedy=args.greedy)
    if not args.quiet:
        for frame in episode.text_frames:
            print(frame)
            print()
            if args.delay:
                time.sleep(args.delay)
    rewards = " ".join(f"{v:.0f}" for v in episode.objective_rewards)
    print(
        f"preference {format_preference(preference)}: return {episode.episode_return:.2f}, "
        f"items collected per objective {rewards}"
    )
    if args.gif:
        save_gif(episode, args.gif)
        print(f"animation saved to {args.gif}")
    return 0


def add_parsers(sub) -> None:
    """Add ``evaluate`` and ``play`` to the ``gpbppo`` subparsers."""
    e = sub.add_parser(
        "evaluate",
        help="mean ± std of return and objective rewards (HV and EUM on MO-Gymnasium envs)",
        description="Evaluate a trained run at one or more preferences (default: "
        "the thesis' selected preferences). A run on a MO-Gymnasium environment (or a JAX "
        "port of one) is evaluated with MORL-Baselines' protocol instead: greedy episodes at "
        "equally spaced weights on the MO-Gymnasium env, the discounted front's hypervolume "
        "and expected utility, and their fractions of the known Pareto front's where "
        "MO-Gymnasium gives one.",
    )
    e.add_argument("run", help="run directory or checkpoint file")
    e.add_argument(
        "--preference",
        action="append",
        default=None,
        help="preference such as 0.7,0.3 (repeatable)",
    )
    e.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="episodes per preference (default 1000; 5 per weight on MO-Gymnasium envs)",
    )
    e.add_argument("--weights", type=positive_int, default=100, help="MO-Gymnasium envs: weights")
    e.add_argument("--gamma", type=float, default=0.99, help="MO-Gymnasium envs: discount")
    e.add_argument(
        "--ref-point",
        default=None,
        help="MO-Gymnasium envs: hypervolume reference point, e.g. 0,-25 (default: stated "
        "per environment)",
    )
    e.add_argument("--seed", type=nonnegative_int, default=0)
    e.add_argument("--greedy", action="store_true", help="take the most likely action")
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "play",
        help="play one episode in the terminal (and save a GIF)",
        description="Play one episode with a trained policy at a preference.",
    )
    p.add_argument("run", help="run directory or checkpoint file")
    p.add_argument("--preference", required=True, help="preference such as 0.7,0.3")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--greedy", action="store_true", help="take the most likely action")
    p.add_argument("--gif", default=None, help="save the episode as an animated GIF")
    p.add_argument("--delay", type=float, default=0.0, help="seconds between printed frames")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=cmd_play)
