"""``gpbppo evaluate`` and ``gpbppo play``: a trained run's return at chosen preferences beside
the optimum of the same episodes, and one episode drawn in the terminal. (``gpbppo optimum``,
the optimum alone on fresh layouts, is ``cli.optimum``.)"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gpbppo.cli.common import (
    MAX_WEIGHTS,
    ROLLOUT_IMPROVEMENT_HELP,
    add_symmetry_argument,
    episodes,
    finite_vector,
    gathering_policy,
    integer,
    number,
    percent,
    seed,
)

QUALITY_NOTE = (
    "optimum: the exact optimum of these same episodes (docs/spec.md §5.3), the quality "
    "measure; the §5.2 ceilings were measured on other layouts"
)


def evaluation_rows(
    policy,
    prefs,
    episodes: int,
    seed: int,
    greedy: bool,
    progress: bool,
    discounted: bool = False,
    rollout_improvement: bool = False,
):
    """``evaluate(...).summary()`` with, per preference, the optimum of the very episodes
    played and the paired fraction of it reached (``evaluation.paired.paired_summary``), the
    docs/spec.md §5.2 ceiling and the fraction of it (``None`` where none is tabulated; kept
    for old readers of ``--json``) and the thesis' GPB PPO figure (``None`` where there is
    none). ``discounted``: also the optimum of the thesis' objective at the policy's own
    gamma (docs/spec.md §5.4) and the fractions against it (``paired_summary``); for a policy
    that observed time, of the objective it learned instead: the discounted return within the
    horizon (``horizon_terminal``). ``rollout_improvement``: the episodes played by the
    greedy policy improved by one step of rollout (``evaluation.planning``)."""
    import jax

    from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.reference import ceiling, thesis_gpb

    key = jax.random.PRNGKey(seed)
    results = evaluate(
        policy,
        prefs,
        episodes,
        key,
        greedy=greedy,
        progress=progress,
        rollout_improvement=rollout_improvement,
    )
    rows = results.summary()
    optimum = evaluation_optimum(policy, results, key)
    own = None
    if discounted and optimum is not None:
        own = evaluation_optimum(
            policy,
            results,
            key,
            gamma=policy.config.gamma,
            horizon_terminal=policy.config.observe_time,
        )
    if optimum is not None:
        for row, paired in zip(rows, paired_summary(results, optimum, own), strict=True):
            row.update(paired)
            if own is not None:  # which objective's cap: the run's own (docs/spec.md §5.4)
                row["discounted_gamma"] = policy.config.gamma
                row["discounted_horizon_terminal"] = policy.config.observe_time
    for row in rows:
        bound = ceiling(policy.env_id, row["preference"])
        row["ceiling"] = bound
        row["fraction_of_ceiling"] = None if bound is None else row["return_mean"] / bound
        thesis = thesis_gpb(policy.env_id, row["preference"])
        row["thesis_gpb"] = None if thesis is None else thesis[1]
    return rows


def print_table(rows: list[dict]) -> None:
    """``evaluation_rows`` as a table: one line per preference (the return's mean ± std, the
    mean optimum of the same episodes, the paired % of it ± its standard error, the % of
    episodes played optimally, the mean items collected per objective, those up to the last
    item of value where recorded, and the thesis' GPB PPO figure); with the training
    objective's optimum in the rows (``discounted``), its % of the optimum and the policy's
    paired % of it as well."""
    from gpbppo.preferences import format_preference

    discounted = bool(rows) and "discounted_optimum_mean" in rows[0]
    on_the_way = bool(rows) and "items_to_last_gain_mean" in rows[0]
    extra = f" {'cap %':>6} {'% of cap':>11}" if discounted else ""
    way = f" {'to last of value':>17}" if on_the_way else ""
    print(
        f"{'preference':<16} {'return':>13} {'optimum':>8} {'% optimum':>12}{extra} "
        f"{'optimal eps':>11} {'items per objective':>20}{way} {'thesis':>7}"
    )
    for row in rows:
        items = " ".join(f"{m:.2f}" for m in row["objective_means"])
        if on_the_way:
            items += f" {' '.join(f'{m:.2f}' for m in row['items_to_last_gain_mean']):>17}"
        optimum = f"{row['optimum_mean']:.2f}" if "optimum_mean" in row else "-"
        frac = percent(row.get("fraction_of_optimum"), row.get("fraction_of_optimum_se"))
        if discounted:
            cap = percent(row["discounted_optimum_fraction"])
            own = percent(
                row["fraction_of_discounted_optimum"], row["fraction_of_discounted_optimum_se"]
            )
            frac += f" {cap:>6} {own:>11}"
        thesis = f"{row['thesis_gpb']:.2f}" if row["thesis_gpb"] else "-"
        ret = f"{row['return_mean']:.2f} ± {row['return_std']:.2f}"
        share = percent(row.get("optimal_share"))
        print(
            f"{format_preference(row['preference']):<16} {ret:>13} {optimum:>8} {frac:>12} "
            f"{share:>11} {items:>20} {thesis:>7}"
        )
    if on_the_way:
        print(
            "to last of value: the items per objective collected up to the last one worth "
            "something at the preference (at a weight of 0: the worthless ones on the way)"
        )
    if discounted:
        gamma = rows[0]["discounted_gamma"]
        objective = (
            f"the run's own objective (the return discounted at {gamma}, counted within the "
            "horizon: it observes time)"
            if rows[0]["discounted_horizon_terminal"]
            else f"the thesis' objective (infinite horizon, discounted at the run's {gamma})"
        )
        print(
            f"cap: the return of the optimal plans of {objective}, docs/spec.md §5.4, as % of "
            "the optimum; % of cap: the policy's paired % of it"
        )


def cmd_evaluate(args: argparse.Namespace) -> int:
    from gpbppo.envs.registry import is_gathering
    from gpbppo.policy import load_policy
    from gpbppo.preferences import SELECTED_PREFERENCES, parse_preference

    policy = load_policy(args.run)
    if args.symmetry is not None and not is_gathering(policy.env_id):
        raise ValueError(f"--symmetry maps a gathering grid; {policy.env_id} is not one")
    policy = policy.with_symmetry(args.symmetry)
    if not is_gathering(policy.env_id):
        for flag, given in (
            ("--discounted-optimum", args.discounted_optimum),
            ("--rollout-improvement", args.rollout_improvement),
        ):
            if given:
                raise ValueError(f"{flag} is defined for the gathering grids, not {policy.env_id}")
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
        policy,
        prefs,
        args.episodes,
        args.seed,
        args.greedy,
        progress=not args.json,
        discounted=args.discounted_optimum,
        rollout_improvement=args.rollout_improvement,
    )
    if args.json:
        print(
            json.dumps(
                {
                    "run": str(args.run),
                    "env_id": policy.env_id,
                    "seed": args.seed,
                    "greedy": args.greedy,
                    "rollout_improvement": args.rollout_improvement,
                    "symmetry": policy.config.symmetry,
                    "results": rows,
                },
                indent=2,
            )
        )
    else:
        print(
            f"{policy.env_id}, {args.episodes} episodes per preference"
            + (
                " played by rollout improvement (each action: every action tried, then the "
                "greedy policy simulated to the horizon)"
                if args.rollout_improvement
                else " (greedy)"
                if args.greedy
                else ""
            )
            + (
                f", averaged over the grid's symmetries ({policy.config.symmetry})"
                if policy.config.symmetry != "none"  # also a run trained averaged
                else ""
            )
            + f"; {QUALITY_NOTE}"
        )
        print_table(rows)
    return 0


def _mo_out_dir(args: argparse.Namespace) -> Path:
    """Where ``front.csv`` and ``front.json`` go: ``--out``, else ``RUN/evaluation`` (beside
    the run's ``metrics.jsonl``; for a checkpoint file, beside its run's)."""
    if args.out is not None:
        return Path(args.out)
    run = Path(args.run)
    if run.is_file():  # RUN/checkpoints/FILE.npz
        run = run.parent.parent if run.parent.name == "checkpoints" else run.parent
    return run / "evaluation"


def _evaluate_mo(args: argparse.Namespace, policy) -> int:
    """MORL-Baselines' protocol on a MO-Gymnasium environment: the front, HV and EUM, with
    MORL-Baselines' defaults (the policy's own discount, EUM over 50 equally spaced weights);
    the per-weight front is written to ``front.csv`` and ``front.json``."""
    import numpy as np

    from gpbppo.evaluation.mo import (
        equally_spaced_preferences,
        evaluate_front,
        known_front,
        morl_baselines_eum_preferences,
        reference_point,
    )
    from gpbppo.preferences import format_preference, parse_preference
    from gpbppo.results_io import write_csv, write_json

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
    # MORL-Baselines discounts with the agent's own gamma (policy_evaluation_mo uses
    # agent.gamma): a different one gives another front than theirs
    gamma = policy.gamma if args.gamma is None else args.gamma
    gamma_source = "the policy's" if args.gamma is None else "--gamma"
    if args.eum_weights is None:
        eum_preferences, eum_source = morl_baselines_eum_preferences(k), "MORL-Baselines' default"
    elif args.eum_weights == 0:
        eum_preferences, eum_source = preferences, "the evaluated weights"
    else:
        eum_preferences, eum_source = (
            equally_spaced_preferences(k, args.eum_weights),
            "--eum-weights",
        )
    front = evaluate_front(
        policy, preferences, args.episodes or 5, gamma, args.seed, progress=not args.json
    )
    metrics = front.metrics(
        reference, known_front(policy.env_id, gamma), eum_preferences=eum_preferences
    )
    report = {
        "run": str(args.run),
        "env_id": policy.env_id,
        "gamma": gamma,
        "gamma_source": gamma_source,
        "episodes": front.episodes,
        "seed": args.seed,
        "reference_point": reference.tolist(),
        "eum_weights": len(eum_preferences),
        "eum_weights_source": eum_source,
        "metrics": metrics,
        "weights": front.preferences.tolist(),
        "returns": front.objective_returns.tolist(),
        "discounted_returns": front.discounted_objective_returns.tolist(),
    }
    out = _mo_out_dir(args)
    out.mkdir(parents=True, exist_ok=True)
    table = front.table()
    report["front_csv"] = str(write_csv(out / "front.csv", table))
    report["front_json"] = str(out / "front.json")
    write_json(out / "front.json", {**report, "front": table})
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    eum_text = (
        "the evaluated weights"
        if args.eum_weights == 0
        else f"{len(eum_preferences)} equally spaced weights ({eum_source})"
    )
    print(
        f"{policy.env_id}: {len(preferences)} weights x {front.episodes} greedy episodes, "
        f"gamma {gamma} ({gamma_source}), reference point {format_preference(reference)}, "
        f"EUM over {eum_text}"
    )
    for name, value in metrics.items():
        print(f"  {name:<28} {value:.4f}")
    points = np.unique(front.discounted_objective_returns.round(4), axis=0)
    print(f"  distinct discounted returns ({len(points)}):")
    for point in points:
        print("   ", " ".join(f"{v:8.3f}" for v in point))
    print(f"  front per weight: {out / 'front.csv'} and {out / 'front.json'}")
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
        type=episodes(),
        default=None,
        help="episodes per preference (default 1000; 5 per weight on MO-Gymnasium envs)",
    )
    e.add_argument(
        "--weights", type=integer(1, MAX_WEIGHTS), default=100, help="MO-Gymnasium envs: weights"
    )
    e.add_argument(
        "--gamma",
        type=number(0.0, 1.0),
        default=None,
        help="MO-Gymnasium envs: discount of the front (default: the policy's own, as "
        "MORL-Baselines' policy_evaluation_mo takes agent.gamma)",
    )
    e.add_argument(
        "--eum-weights",
        type=integer(0, MAX_WEIGHTS),
        default=None,
        help="MO-Gymnasium envs: EUM over this many equally spaced weights (default 50, "
        "MORL-Baselines'; 0: over the evaluated weights)",
    )
    e.add_argument(
        "--out",
        default=None,
        help="MO-Gymnasium envs: folder for front.csv and front.json, the front per weight "
        "(default: RUN/evaluation)",
    )
    e.add_argument(
        "--ref-point",
        type=finite_vector,
        default=None,
        help="MO-Gymnasium envs: hypervolume reference point, e.g. 0,-25 (default: stated "
        "per environment)",
    )
    e.add_argument("--seed", type=seed, default=0)
    e.add_argument("--greedy", action="store_true", help="take the most likely action")
    e.add_argument(
        "--discounted-optimum",
        action="store_true",
        help="gathering grids: also the optimum of the objective the run was trained on "
        "(docs/spec.md §5.4; the return discounted at the run's gamma: over an infinite horizon "
        "for a run that does not observe time, the thesis', within the horizon for one that "
        "does), its %% of the optimum and the policy's %% of it (gather-3obj: 0.4-2 s per "
        "episode; within the horizon, a gather-3obj layout may hold at most 16 items of "
        "positive value)",
    )
    e.add_argument(
        "--rollout-improvement",
        action="store_true",
        help=ROLLOUT_IMPROVEMENT_HELP,
    )
    add_symmetry_argument(e)
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "play",
        help="play one episode in the terminal (and save a GIF)",
        description="Play one episode with a trained policy at a preference.",
    )
    p.add_argument("run", help="run directory or checkpoint file")
    p.add_argument("--preference", required=True, help="preference such as 0.7,0.3")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--greedy", action="store_true", help="take the most likely action")
    p.add_argument("--gif", default=None, help="save the episode as an animated GIF")
    p.add_argument(
        "--delay", type=number(0.0, 10.0), default=0.0, help="seconds between printed frames"
    )
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=cmd_play)
