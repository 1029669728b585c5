"""``gpbppo optimum``: the exact optimum (docs/spec.md §5.3) at chosen preferences on freshly
drawn layouts, the ones ``gpbppo evaluate --seed`` plays, optionally beside the optimum of the
thesis' discounted objective (§5.4)."""

from __future__ import annotations

import argparse
import json
import time

from gpbppo.cli.common import episodes, number, percent, seed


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
            frac = percent(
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


def add_parser(sub) -> None:
    """Add ``optimum`` to the ``gpbppo`` subparsers."""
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
