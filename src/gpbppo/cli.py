"""``gpbppo`` command line: quickstart, train, evaluate, play.

Every error a user can cause (bad preference, unknown env, missing or corrupt checkpoint,
bad flag value) ends in one line on stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gpbppo.preferences import SAMPLINGS, SELECTED_PREFERENCES, format_preference


def _positive_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from err
    if value < 1 or value != float(text):
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from err
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


# ----------------------------------------------------------------------------- commands
def cmd_train(args: argparse.Namespace) -> int:
    from gpbppo.envs.registry import canonical_id, make
    from gpbppo.ppo.config import PPOConfig
    from gpbppo.preferences import parse_preference
    from gpbppo.training import load_run_config, train

    if args.resume is not None:
        run = Path(args.resume)
        config = load_run_config(run)
        print(
            f"resuming {run} ({config.env_id}, {config.total_steps:,} steps; the run's own "
            "config and seed are used)"
        )
        train(config, out=run, progress=not args.quiet, resume=True)
        print(f"done; checkpoint in {run / 'checkpoints'}")
        return 0
    if args.out is None:
        raise ValueError("give --out DIR for a new run, or --resume DIR to continue one")
    env_id = canonical_id(args.env).removesuffix("-v0")
    env, _ = make(env_id)
    preference = None
    if args.preference is not None:
        preference = tuple(float(v) for v in parse_preference(args.preference, env.num_objectives))
    config = PPOConfig(
        env_id=env_id,
        total_steps=args.steps,
        sampling=args.sampling,
        preference=preference,
        num_envs=args.num_envs,
        learning_rate=args.lr,
    ).validate(env.num_objectives)
    out = Path(args.out)
    kind = f"standard PPO at {format_preference(preference)}" if preference else "GPB PPO"
    print(f"training {kind} on {env_id} for {config.total_steps:,} steps -> {out}")
    start = time.perf_counter()
    train(config, seed=args.seed, out=out, progress=not args.quiet)
    print(f"done in {time.perf_counter() - start:.0f}s; checkpoint in {out / 'checkpoints'}")
    return 0


def _evaluation_rows(policy, prefs, episodes: int, seed: int, greedy: bool, progress: bool):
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


def _print_table(rows: list[dict]) -> None:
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
    from gpbppo.policy import load_policy
    from gpbppo.preferences import parse_preference

    policy = load_policy(args.run)
    k = policy.num_objectives
    if args.preference:
        prefs = [parse_preference(p, k) for p in args.preference]
    else:
        prefs = list(SELECTED_PREFERENCES[k]) if k in SELECTED_PREFERENCES else None
        if prefs is None:
            raise ValueError("give --preference for an environment without selected preferences")
    rows = _evaluation_rows(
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
        _print_table(rows)
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from gpbppo.play import play_episode, save_gif
    from gpbppo.policy import load_policy
    from gpbppo.preferences import parse_preference

    policy = load_policy(args.run)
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


def cmd_quickstart(args: argparse.Namespace) -> int:
    from gpbppo.policy import load_policy
    from gpbppo.ppo.config import PPOConfig
    from gpbppo.training import train

    out = Path(args.out)
    config = PPOConfig(
        env_id="gather-2obj", total_steps=args.steps, learning_rate=args.lr, num_envs=args.num_envs
    )
    print(
        f"1/2 training GPB PPO on gather-2obj for {config.total_steps:,} steps "
        f"({config.num_envs} envs, seed {args.seed}) -> {out}"
    )
    start = time.perf_counter()
    train(config, seed=args.seed, out=out, progress=not args.quiet)
    print(f"    trained in {time.perf_counter() - start:.0f}s")
    policy = load_policy(out)
    print(f"2/2 evaluating at the thesis' 10 preferences, {args.episodes} episodes each")
    rows = _evaluation_rows(
        policy, SELECTED_PREFERENCES[2], args.episodes, args.seed, False, progress=not args.quiet
    )
    _print_table(rows)
    mean_frac = sum(r["fraction_of_ceiling"] for r in rows) / len(rows)
    print(
        f"mean return {sum(r['return_mean'] for r in rows) / len(rows):.2f}, "
        f"{100 * mean_frac:.1f}% of the ceiling on average (the thesis trains 9e6 steps; "
        f"try `gpbppo train --steps 9e6`). Checkpoint: {out}"
    )
    (out / "quickstart.json").write_text(json.dumps(rows, indent=2))
    return 0


def _baselines(runs: list[str] | None) -> dict | None:
    from gpbppo.policy import load_policy

    if not runs:
        return None
    out = {}
    for run in runs:
        policy = load_policy(run)
        if policy.config.preference is None:
            raise ValueError(f"--ppo {run} is a GPB PPO run; standard PPO runs have --preference")
        out[tuple(policy.config.preference)] = policy
    return out


def cmd_eval(args: argparse.Namespace) -> int:
    from gpbppo.experiments import protocols
    from gpbppo.policy import load_policy

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.protocol == "front":
        summary = protocols.front(
            load_policy(args.run), out, args.episodes, args.seed, progress=True
        )
        print(
            f"hypervolume {summary['hypervolume']:.3f} (reference {summary['reference_point']}),"
            f" expected utility {summary['expected_utility']:.3f}, sparsity "
            f"{summary['sparsity']:.4f}, cardinality {summary['cardinality']}"
        )
    elif args.protocol == "compare":
        rows = protocols.compare(
            load_policy(args.run), _baselines(args.ppo), out, args.episodes, args.seed
        )
        for r in rows:
            print(
                f"{format_preference(r['preference']):<16} {r['method']:<4} "
                f"{r['return_mean']:.2f} ± {r['return_std']:.2f}"
            )
    elif args.protocol == "granularity":
        models = {}
        for item in args.model:
            name, sep, run = item.partition("=")
            if not sep:
                raise ValueError(f"--model takes NAME=RUN (e.g. float=runs/gpb), got {item!r}")
            models[name] = load_policy(run)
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
    elif args.protocol == "time-shift":
        protocols.time_shift(
            load_policy(args.run), _baselines(args.ppo), out, args.episodes, args.seed
        )
    elif args.protocol == "region-shift":
        rows = protocols.region_shift(
            load_policy(args.run),
            out,
            tuple(args.lookahead),
            args.rollouts,
            args.episodes,
            args.seed,
        )
        for r in rows:
            print(
                f"L={r['L']:<3} return {r['return_mean']:.2f} ± {r['return_std']:.2f}, "
                f"transitions {r['transitions']:.1f}, distinct preferences "
                f"{r['distinct_preferences']}"
            )
    print(f"results written to {out}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from gpbppo.experiments.reproduce import reproduce

    report = reproduce(args.experiment, args.out, args.budget, args.seed, progress=not args.quiet)
    print(f"report: {report}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from gpbppo.experiments.report import write_report

    env_id = args.env
    path = write_report(
        Path(args.dir), args.title or f"Evaluation of {env_id}", env_id, args.note or []
    )
    print(f"report: {path}")
    return 0


# ------------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpbppo",
        description="Generalized Preference-Based PPO: one policy for any preference over "
        "objectives.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    q = sub.add_parser(
        "quickstart",
        help="train GPB PPO briefly on gather-2obj and evaluate it",
        description="Train GPB PPO on gather-2obj (a few minutes on 2 CPU cores) "
        "and print its return at the thesis' 10 preferences beside the ceiling.",
    )
    q.add_argument("--steps", type=_positive_int, default=500_000, help="training steps")
    q.add_argument("--num-envs", type=_positive_int, default=16, help="parallel environments")
    q.add_argument(
        "--lr",
        type=float,
        default=1e-3,
        help="initial learning rate (higher than Table A.1's 3e-4 for a short run)",
    )
    q.add_argument("--episodes", type=_positive_int, default=500, help="episodes per preference")
    q.add_argument("--seed", type=_seed, default=0)
    q.add_argument("--out", default="runs/quickstart", help="run directory")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(func=cmd_quickstart)

    t = sub.add_parser(
        "train",
        help="train GPB PPO (or standard PPO with --preference)",
        description="Train GPB PPO; with --preference, standard PPO at that fixed "
        "preference (the same trainer).",
    )
    t.add_argument("--env", default="gather-2obj", help="environment id (gather-2obj, gather-3obj)")
    t.add_argument(
        "--steps", type=_positive_int, default=9_000_000, help="environment steps (accepts 9e6)"
    )
    t.add_argument("--seed", type=_seed, default=0)
    t.add_argument("--out", default=None, help="run directory of a new run (e.g. runs/NAME)")
    t.add_argument(
        "--resume",
        default=None,
        metavar="RUN",
        help="continue the run in this directory from its newest checkpoint",
    )
    t.add_argument(
        "--preference", default=None, help="fixed preference, e.g. 0.7,0.3: trains standard PPO"
    )
    t.add_argument(
        "--sampling",
        choices=SAMPLINGS,
        default="float",
        help="training preference granularity (GPB PPO)",
    )
    t.add_argument("--num-envs", type=_positive_int, default=16, help="parallel environments")
    t.add_argument("--lr", type=float, default=3e-4, help="initial learning rate")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser(
        "evaluate",
        help="mean ± std of return and objective rewards",
        description="Evaluate a trained run at one or more preferences (default: "
        "the thesis' selected preferences).",
    )
    e.add_argument("run", help="run directory or checkpoint file")
    e.add_argument(
        "--preference",
        action="append",
        default=None,
        help="preference such as 0.7,0.3 (repeatable)",
    )
    e.add_argument("--episodes", type=_positive_int, default=1000)
    e.add_argument("--seed", type=_seed, default=0)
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
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--greedy", action="store_true", help="take the most likely action")
    p.add_argument("--gif", default=None, help="save the episode as an animated GIF")
    p.add_argument("--delay", type=float, default=0.0, help="seconds between printed frames")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=cmd_play)

    ev = sub.add_parser(
        "eval",
        help="run one evaluation protocol of the thesis (SPEC §4)",
        description="Run one of the five evaluation protocols; results files "
        "(CSV + JSON) go to --out.",
    )
    protocols = ev.add_subparsers(dest="protocol", required=True, metavar="PROTOCOL")
    specs = {
        "front": ("Pareto front over the 0.01 grid + hypervolume, EU, sparsity", 100),
        "compare": ("GPB PPO vs standard PPO at the selected preferences", 1000),
        "granularity": ("models trained with different sampling granularities", 100),
        "time-shift": ("preference changing every P steps inside an episode", 200),
        "region-shift": ("region preferences with look-ahead rollouts", 200),
    }
    for name, (text, episodes) in specs.items():
        e2 = protocols.add_parser(name, help=text, description=text)
        if name != "granularity":
            e2.add_argument("run", help="GPB PPO run directory or checkpoint")
        else:
            e2.add_argument(
                "--model",
                action="append",
                required=True,
                metavar="NAME=RUN",
                help="a model to compare, e.g. float=runs/gpb (repeatable)",
            )
        if name in ("compare", "time-shift"):
            e2.add_argument(
                "--ppo",
                action="append",
                default=None,
                metavar="RUN",
                help="standard PPO run (repeatable; keyed by its preference)",
            )
        if name == "region-shift":
            e2.add_argument(
                "--lookahead",
                type=_positive_int,
                nargs="+",
                default=[1, 5, 10, 15],
                help="look-ahead lengths L",
            )
            e2.add_argument("--rollouts", type=_positive_int, default=5, help="rollouts M")
        e2.add_argument("--episodes", type=_positive_int, default=episodes)
        e2.add_argument("--seed", type=_seed, default=0)
        e2.add_argument("--out", required=True, help="results directory")
        e2.set_defaults(func=cmd_eval)

    r = sub.add_parser(
        "reproduce",
        help="train every model of a thesis experiment, run all protocols, write report.md",
        description="Reproduce exp1 (gather-2obj) or exp2 (gather-3obj): models, "
        "the five protocols, figures and DIR/report.md. Rerun with the same --out "
        "to resume.",
    )
    r.add_argument("experiment", choices=["exp1", "exp2"])
    r.add_argument("--out", required=True, help="study directory")
    r.add_argument(
        "--budget",
        choices=["small", "full"],
        default="small",
        help="small: minutes on 2 cores; full: the thesis' Table A.1 budget",
    )
    r.add_argument("--seed", type=_seed, default=0)
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=cmd_reproduce)

    rp = sub.add_parser(
        "report",
        help="draw DIR/report.md and figures from DIR/results",
        description="Write DIR/report.md and DIR/figures/ from the results files "
        "in DIR/results (a section for each protocol found).",
    )
    rp.add_argument("dir", help="directory holding results/ (e.g. the --out of reproduce)")
    rp.add_argument("--env", default="gather-2obj", help="environment id (for thesis figures)")
    rp.add_argument("--title", default=None)
    rp.add_argument("--note", action="append", default=None, help="a line under the title")
    rp.set_defaults(func=cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:  # CheckpointError is a ValueError
        print(f"gpbppo {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
