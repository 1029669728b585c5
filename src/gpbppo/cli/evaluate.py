"""``gpbppo evaluate``, ``gpbppo optimum`` and ``gpbppo play``: a trained run's return at
chosen preferences beside the optimum of the same episodes, the optimum alone on fresh
layouts, and one episode drawn in the terminal."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gpbppo.cli.common import (
    MAX_WEIGHTS,
    add_symmetry_argument,
    episodes,
    finite_vector,
    gathering_policy,
    integer,
    number,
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
):
    """``evaluate(...).summary()`` with, per preference, the optimum of the very episodes
    played and the paired fraction of it reached (``evaluation.paired.paired_summary``), the
    docs/spec.md §5.2 ceiling and the fraction of it (``None`` where none is tabulated; kept
    for old readers of ``--json``) and the thesis' GPB PPO figure (``None`` where there is
    none). ``discounted``: also the optimum of the thesis' objective at the policy's own
    gamma (docs/spec.md §5.4) and the fractions against it (``paired_summary``); for a policy
    that observed time, of the objective it learned instead: the discounted return within the
    horizon (``horizon_terminal``)."""
    import jax

    from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.reference import ceiling, thesis_gpb

    key = jax.random.PRNGKey(seed)
    results = evaluate(policy, prefs, episodes, key, greedy=greedy, progress=progress)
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


def _percent(fraction, se=None) -> str:
    if fraction is None:
        return "-"
    return f"{100 * fraction:.1f}" + ("" if se is None else f" ± {100 * se:.1f}")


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
        frac = _percent(row.get("fraction_of_optimum"), row.get("fraction_of_optimum_se"))
        if discounted:
            cap = _percent(row["discounted_optimum_fraction"])
            own = _percent(
                row["fraction_of_discounted_optimum"], row["fraction_of_discounted_optimum_se"]
            )
            frac += f" {cap:>6} {own:>11}"
        thesis = f"{row['thesis_gpb']:.2f}" if row["thesis_gpb"] else "-"
        ret = f"{row['return_mean']:.2f} ± {row['return_std']:.2f}"
        share = _percent(row.get("optimal_share"))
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
        if args.discounted_optimum:
            raise ValueError(
                f"--discounted-optimum is defined for the gathering grids, not {policy.env_id}"
            )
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
    )
    if args.json:
        print(
            json.dumps(
                {
                    "run": str(args.run),
                    "env_id": policy.env_id,
                    "seed": args.seed,
                    "greedy": args.greedy,
                    "symmetry": policy.config.symmetry,
                    "results": rows,
                },
                indent=2,
            )
        )
    else:
        print(
            f"{policy.env_id}, {args.episodes} episodes per preference"
            f"{' (greedy)' if args.greedy else ''}"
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


def optimum_rows(
    env_id: str,
    prefs,
    episodes: int,
    seed: int,
    gamma: float | None = None,
    horizon_terminal: bool = False,
) -> list[dict]:
    """The mean optimum (± its standard error) at each preference of ``prefs (P, K)`` over
    ``episodes`` layouts per preference: the layouts ``evaluate`` draws for ``seed`` (episode
    ``e`` at the preference of index ``p``: ``optimum.evaluation_reset_keys``), so they are
    the ``optimum_mean`` of ``gpbppo evaluate --seed`` at the same preference list. Each row
    also holds the optimal plans' mean items per objective and the seconds it took; with
    ``gamma``, the mean return of the thesis' objective's optimal plans at that discount
    (docs/spec.md §5.4; with ``horizon_terminal``, of the discounted return within the horizon,
    a learner's that observes time) and their paired fraction of the optimum ± its standard
    error."""
    import jax
    import numpy as np

    from gpbppo.envs.registry import make
    from gpbppo.evaluation.optimum import evaluation_reset_keys, optimum_of_episodes, reset_states
    from gpbppo.evaluation.paired import paired_fraction

    env, params = make(env_id)
    prefs = np.asarray(prefs, np.float32)
    keys = evaluation_reset_keys(jax.random.PRNGKey(seed), len(prefs), episodes)
    states = reset_states(env, params, keys)  # leaves (P, E, ...)
    rows = []
    for p, w in enumerate(prefs):
        start = time.perf_counter()
        layouts = jax.tree.map(lambda x, p=p: x[p], states)
        plans = optimum_of_episodes(env, params, layouts, w)
        returns = plans.returns
        rows.append(
            {
                "preference": [round(float(v), 6) for v in w],
                "episodes": episodes,
                "optimum_mean": float(returns.mean()),
                "optimum_std": float(returns.std()),
                "optimum_se": float(returns.std(ddof=1) / np.sqrt(episodes))
                if episodes > 1
                else None,
                "optimum_items_mean": [float(v) for v in plans.objective_counts.mean(0)],
            }
        )
        if gamma is not None:
            own = optimum_of_episodes(
                env, params, layouts, w, gamma=gamma, horizon_terminal=horizon_terminal
            )
            cap = paired_fraction(own.returns, returns)
            rows[-1].update(
                {
                    "discounted_optimum_mean": float(own.returns.mean()),
                    "discounted_optimum_fraction": float(cap.fraction[0]),
                    "discounted_optimum_fraction_se": float(cap.std_error[0])
                    if episodes > 1
                    else None,
                }
            )
        rows[-1]["seconds"] = time.perf_counter() - start
    return rows


def cmd_optimum(args: argparse.Namespace) -> int:
    from gpbppo.envs.registry import canonical_id, is_gathering, make, resolve_env_id
    from gpbppo.preferences import SELECTED_PREFERENCES, format_preference, parse_preference

    env_id = canonical_id(resolve_env_id(args.env))  # a variant file: registered by its name
    if not is_gathering(env_id):
        raise ValueError(
            "the exact optimum is defined for the gathering grids (gather-2obj, gather-3obj "
            f"and variants), not {args.env}"
        )
    env, params = make(env_id)
    k = env.num_objectives
    if args.preference:
        prefs = [parse_preference(p, k) for p in args.preference]
    elif k in SELECTED_PREFERENCES:
        prefs = list(SELECTED_PREFERENCES[k])
    else:
        raise ValueError("give --preference for an environment without selected preferences")
    start = time.perf_counter()
    if args.horizon_terminal and args.discounted is None:
        raise ValueError("--horizon-terminal qualifies --discounted GAMMA: give both")
    rows = optimum_rows(
        env_id, prefs, args.episodes, args.seed, args.discounted, args.horizon_terminal
    )
    seconds = time.perf_counter() - start
    horizon = int(params.max_steps)
    if args.json:
        report = {
            "env_id": env_id,
            "episodes": args.episodes,
            "seed": args.seed,
            "horizon": horizon,
            "discounted_gamma": args.discounted,
            "discounted_horizon_terminal": args.horizon_terminal,
            "seconds": seconds,
            "results": rows,
        }
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"{env_id}: the exact optimum (docs/spec.md §5.3) of {args.episodes} layouts per "
        f"preference, horizon {horizon} (the layouts `gpbppo evaluate --seed {args.seed}` plays)"
    )
    own = args.discounted is not None
    name = "own objective" if args.horizon_terminal else "thesis objective"
    extra = f" {name:>16} {'% optimum':>11}" if own else ""
    print(f"{'preference':<18} {'optimum':>15}{extra} {'items per objective':>20} {'seconds':>8}")
    for row in rows:
        se = "" if row["optimum_se"] is None else f" ± {row['optimum_se']:.3f}"
        items = " ".join(f"{m:.2f}" for m in row["optimum_items_mean"])
        cells = f"{row['optimum_mean']:>8.3f}{se:<7}"
        if own:
            frac = _percent(
                row["discounted_optimum_fraction"], row["discounted_optimum_fraction_se"]
            )
            cells += f" {row['discounted_optimum_mean']:>16.3f} {frac:>11}"
        print(
            f"{format_preference(row['preference']):<18} {cells} {items:>20} {row['seconds']:>8.2f}"
        )
    if own and args.horizon_terminal:
        print(
            f"own objective: the return of the plans optimal for the return discounted at "
            f"{args.discounted} within the {horizon} steps, which a learner that observes time "
            "and treats the horizon as terminal optimises (docs/spec.md §5.4); % optimum: paired"
        )
    elif own:
        print(
            f"thesis objective: the return within {horizon} steps of the plans optimal for the "
            f"infinite-horizon return discounted at {args.discounted}, which a learner that "
            "does not observe time optimises (docs/spec.md §5.4); % optimum: paired"
        )
    print(f"computed in {seconds:.1f}s")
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
    """Add ``evaluate``, ``optimum`` and ``play`` to the ``gpbppo`` subparsers."""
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
    add_symmetry_argument(e)
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.set_defaults(func=cmd_evaluate)

    o = sub.add_parser(
        "optimum",
        help="the exact optimum's mean at preferences, on freshly drawn layouts",
        description="The mean exact optimum (docs/spec.md §5.3: the best return any policy can "
        "reach, per layout) ± its standard error at each preference (default: the selected "
        "preferences of the environment), over the layouts `gpbppo evaluate --seed` draws.",
    )
    o.add_argument(
        "--env", default="gather-2obj", help="a gathering environment id or variant file"
    )
    o.add_argument(
        "--preference",
        action="append",
        default=None,
        help="preference such as 0.7,0.3 (repeatable)",
    )
    o.add_argument("--episodes", type=episodes(), default=1000, help="layouts per preference")
    o.add_argument("--seed", type=seed, default=0)
    o.add_argument(
        "--discounted",
        type=number(0.0, 1.0, low_open=True, high_open=True),
        default=None,
        metavar="GAMMA",
        help="also the return of the plans optimal for the thesis' objective, the "
        "infinite-horizon return discounted at GAMMA (e.g. 0.995; docs/spec.md §5.4), and "
        "its paired %% of the optimum (gather-3obj: 0.4-2 s per layout)",
    )
    o.add_argument(
        "--horizon-terminal",
        action="store_true",
        help="with --discounted: the return discounted at GAMMA within the horizon instead, the "
        "objective of a run that observes time (observe_time, the project preset's; "
        "gather-3obj: 8-17 s per layout with all 18 items in play)",
    )
    o.add_argument("--json", action="store_true", help="print JSON instead of a table")
    o.set_defaults(func=cmd_optimum)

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
