"""``gpbppo record``, ``gpbppo infer`` and ``gpbppo align``: demonstrations, preference
inference and aligning several experts (``gpbppo.alignment``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gpbppo.cli.common import (
    MAX_GRID_EPISODES,
    episodes,
    gathering_policy,
    integer,
    number,
    seed,
    word_or_number,
)


def cmd_record(args: argparse.Namespace) -> int:
    import jax

    from gpbppo.alignment.demos import record_demonstrations, save_demonstrations
    from gpbppo.preferences import format_preference, parse_preference

    policy = gathering_policy(args.run, "gpbppo record")
    w = parse_preference(args.preference, policy.num_objectives)
    demos = record_demonstrations(
        policy, w, args.episodes, jax.random.PRNGKey(args.seed), greedy=args.greedy
    )
    path = save_demonstrations(args.out, demos)
    print(
        f"recorded {demos.num_episodes} episodes ({demos.num_transitions} steps) of "
        f"{policy.env_id} at {format_preference(w)} -> {path}"
    )
    return 0


def cmd_infer(args: argparse.Namespace) -> int:
    from gpbppo.alignment.demos import load_demonstrations
    from gpbppo.alignment.infer import infer_preference, preference_error
    from gpbppo.preferences import format_preference

    policy = gathering_policy(args.run, "gpbppo infer")
    demos = load_demonstrations(args.demos)
    coarse = args.coarse_step
    coarse = "auto" if coarse == "auto" else None if coarse == "none" else float(coarse)
    estimate = infer_preference(policy, demos, grid_step=args.grid_step, coarse_step=coarse)
    summary = estimate.to_dict()
    if demos.preference is not None:
        summary["true_preference"] = [round(float(v), 6) for v in demos.preference]
        summary["error"] = round(preference_error(estimate.preference, demos.preference), 6)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"inferred preference {format_preference(estimate.preference)} from "
        f"{estimate.num_episodes} episodes ({estimate.num_transitions} steps)"
    )
    print(
        f"posterior mean {format_preference(estimate.mean)}, std "
        f"{format_preference(estimate.std)}; 90% credible set: {estimate.credible_size} grid "
        f"points within {estimate.credible_radius:.3f} of the estimate"
    )
    if demos.preference is not None:
        print(
            f"the file's true preference {format_preference(demos.preference)}: error "
            f"{summary['error']:.3f} (||w_hat - w||_1 / 2)"
        )
    return 0


def cmd_align(args: argparse.Namespace) -> int:
    from gpbppo.alignment.align import RULES, align, describe_alignment, load_experts
    from gpbppo.preferences import format_preference

    policy = gathering_policy(args.run, "gpbppo align")
    experts = load_experts(args.experts, policy)
    for e in experts:
        if e.inferred is not None:
            print(
                f"{e.name}: preference {format_preference(e.preference)} inferred from its "
                f"demonstrations (posterior std {format_preference(e.inferred['posterior_std'])})"
            )
    rules = RULES if args.rule == "both" else (args.rule,)
    results = []
    for rule in rules:  # only maxmin measures a front: once, also under --rule both
        alignment = align(
            policy,
            experts,
            rule,
            args.episodes,
            args.seed,
            lookahead=args.lookahead,
            rollouts=args.rollouts,
            front_episodes=args.front_episodes,
        )
        results.append(alignment.to_dict())
        print("\n".join(describe_alignment(alignment)))
    if args.json:
        from gpbppo.files import atomic_write_text

        path = Path(args.json)
        atomic_write_text(path, json.dumps({"run": str(args.run), "alignments": results}, indent=2))
        print(f"written to {path}")
    return 0


def add_parsers(sub) -> None:
    """Add ``record``, ``infer`` and ``align`` to the ``gpbppo`` subparsers."""
    r = sub.add_parser(
        "record",
        help="record demonstrations of a trained policy at a preference",
        description="Record episodes of a policy acting at a preference as a demonstrations "
        "file (.npz or .json; format in gpbppo.alignment.demos).",
    )
    r.add_argument("run", help="run directory or checkpoint file (GPB or standard PPO)")
    r.add_argument("--preference", required=True, help="preference such as 0.7,0.3")
    # observations of 5,000 gather-3obj episodes fit what load_demonstrations reads back
    r.add_argument("--episodes", type=episodes(5_000), default=10)
    r.add_argument("--seed", type=seed, default=0)
    r.add_argument("--greedy", action="store_true", help="take the most likely action")
    r.add_argument("--out", required=True, help="demonstrations file (.npz or .json)")
    r.set_defaults(func=cmd_record)

    i = sub.add_parser(
        "infer",
        help="infer an expert's preference from demonstrations",
        description="The maximum-likelihood preference of the expert who made the "
        "demonstrations, under a GPB PPO policy, with its posterior over the simplex grid.",
    )
    i.add_argument("run", help="GPB PPO run directory or checkpoint")
    i.add_argument("--demos", required=True, help="demonstrations file (.npz or .json)")
    # 0.001: 501,501 candidates for 3 objectives; finer grids do not fit in memory
    i.add_argument(
        "--grid-step", type=number(0.001, 1.0), default=0.01, help="resolution of the estimate"
    )
    i.add_argument(
        "--coarse-step",
        type=word_or_number(("auto", "none"), 0.001, 1.0),
        default="auto",
        help="coarse-to-fine search from this step; 'none' evaluates every grid point; "
        "'auto': 0.05 for 3+ objectives, none for 2",
    )
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    i.set_defaults(func=cmd_infer)

    a = sub.add_parser(
        "align",
        help="align the policy with several experts (mean and max-min rules)",
        description="Combine experts (preferences given or inferred from demonstrations, "
        "optionally scoped to time steps or regions) into the preference(s) the agent "
        "follows, and report each expert's own return.",
    )
    a.add_argument("run", help="GPB PPO run directory or checkpoint")
    a.add_argument("--experts", required=True, help="experts file (JSON)")
    a.add_argument("--rule", choices=["mean", "maxmin", "both"], default="both")
    a.add_argument("--episodes", type=episodes(), default=500)
    a.add_argument(
        "--front-episodes",
        type=episodes(MAX_GRID_EPISODES),
        default=100,
        help="episodes per grid preference for the front that maxmin searches",
    )
    a.add_argument("--lookahead", type=integer(1, 1000), default=1, help="L for region scopes")
    a.add_argument("--rollouts", type=integer(1, 100), default=5, help="M for region scopes")
    a.add_argument("--seed", type=seed, default=0)
    a.add_argument("--json", default=None, metavar="FILE", help="also write the results here")
    a.set_defaults(func=cmd_align)
