"""The ``gpbppo`` subcommands: each takes the parsed arguments and returns an exit status.

Heavy imports (JAX, the trainer) happen inside the commands so that ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

from gpbppo.preferences import SELECTED_PREFERENCES, format_preference


def cmd_train(args: argparse.Namespace) -> int:
    from gpbppo.envs.registry import is_gathering, make_env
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
        with _trackers(args, run, config) as trackers:
            train(
                config,
                out=run,
                progress=not args.quiet,
                resume=True,
                **_eval_options(args),
                trackers=trackers,
            )
        print(f"done; checkpoint in {run / 'checkpoints'}")
        return 0
    if args.out is None:
        raise ValueError("give --out DIR for a new run, or --resume DIR to continue one")
    env_id = args.env.removesuffix("-v0") if is_gathering(args.env) else args.env
    env, _ = make_env(env_id, args.rollout)
    preference = None
    if args.preference is not None:
        preference = tuple(float(v) for v in parse_preference(args.preference, env.num_objectives))
    flagged = {
        "env_id": ("--env", env_id),
        "total_steps": ("--steps", args.steps),
        "sampling": ("--sampling", args.sampling),
        "preference": ("--preference", preference),
        "num_envs": ("--num-envs", args.num_envs),
        "learning_rate": ("--lr", args.lr),
        "rollout": ("--rollout", args.rollout),
    }
    options = _config_options(args.set)
    for name in options.keys() & flagged.keys():
        raise ValueError(f"--set {name}: give it with {flagged[name][0]}")
    fields = {name: value for name, (_, value) in flagged.items()}
    config = PPOConfig(**fields, **options).validate(env.num_objectives)
    out = Path(args.out)
    kind = f"standard PPO at {format_preference(preference)}" if preference else "GPB PPO"
    print(f"training {kind} on {env_id} for {config.total_steps:,} steps -> {out}")
    start = time.perf_counter()
    with _trackers(args, out, config) as trackers:
        train(
            config,
            seed=args.seed,
            out=out,
            progress=not args.quiet,
            trackers=trackers,
            **_eval_options(args),
        )
    print(f"done in {time.perf_counter() - start:.0f}s; checkpoint in {out / 'checkpoints'}")
    return 0


def _eval_options(args: argparse.Namespace) -> dict:
    if args.eval_every < 0 or args.eval_weights < 1 or args.eval_episodes < 1:
        raise ValueError("--eval-every must be >= 0, --eval-weights and --eval-episodes >= 1")
    return {
        "eval_every": args.eval_every,
        "eval_weights": args.eval_weights,
        "eval_episodes": args.eval_episodes,
    }


@contextlib.contextmanager
def _trackers(args: argparse.Namespace, run: Path, config):
    """The ``--track`` loggers for a run, closed (W&B run finished) however training ends."""
    from gpbppo.tracking import make_trackers

    trackers = make_trackers(
        args.track, run, config.to_dict(), run.name, args.wandb_project, args.wandb_mode
    )
    try:
        yield trackers
    finally:
        for tracker in trackers:
            tracker.close()


def _config_options(pairs: list[str] | None) -> dict:
    """``["gamma=0.99", "mlp_features=[64,64]"]`` -> config fields (values parsed as JSON)."""
    from gpbppo.ppo.config import PPOConfig

    fields = PPOConfig.__dataclass_fields__
    options = {}
    for pair in pairs or []:
        name, sep, text = pair.partition("=")
        if not sep or name not in fields:
            raise ValueError(
                f"--set takes FIELD=VALUE with a config field, got {pair!r} "
                f"(fields: {', '.join(fields)})"
            )
        if isinstance(fields[name].default, str):
            value = text  # string fields as written (sampling=0.05 is the string "0.05")
        else:
            try:
                value = json.loads(text)
            except json.JSONDecodeError as err:
                raise ValueError(f"--set {name}: {text!r} is not a JSON value ({err})") from None
        options[name] = tuple(value) if isinstance(value, list) else value
    return options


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
    from gpbppo.envs.registry import is_gathering
    from gpbppo.policy import load_policy
    from gpbppo.preferences import parse_preference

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


def _evaluate_mo(args: argparse.Namespace, policy) -> int:
    """MORL-Baselines' protocol on a MO-Gymnasium environment: the front, HV and EUM."""
    import numpy as np

    from gpbppo.evaluation.mo import (
        equally_spaced_weights,
        evaluate_front,
        known_front,
        reference_point,
    )
    from gpbppo.preferences import parse_preference

    k = policy.num_objectives
    if args.preference:
        weights = np.stack([parse_preference(p, k) for p in args.preference])
    else:
        weights = equally_spaced_weights(k, args.weights)
    if args.ref_point is not None:
        reference = np.array([float(v) for v in args.ref_point.split(",")])
        if reference.shape != (k,):
            raise ValueError(f"--ref-point needs {k} values, got {args.ref_point!r}")
    else:
        reference = reference_point(policy.env_id)
    front = evaluate_front(
        policy, weights, args.episodes or 5, args.gamma, args.seed, progress=not args.json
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
                    "weights": front.weights.tolist(),
                    "returns": front.returns.tolist(),
                    "discounted_returns": front.discounted.tolist(),
                },
                indent=2,
            )
        )
        return 0
    print(
        f"{policy.env_id}: {len(weights)} weights x {front.episodes} greedy episodes, "
        f"gamma {args.gamma}, reference point {format_preference(reference)}"
    )
    for name, value in metrics.items():
        print(f"  {name:<28} {value:.4f}")
    points = np.unique(front.discounted.round(4), axis=0)
    print(f"  distinct discounted returns ({len(points)}):")
    for point in points:
        print("   ", " ".join(f"{v:8.3f}" for v in point))
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from gpbppo.play import play_episode, save_gif
    from gpbppo.preferences import parse_preference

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
    if not runs:
        return None
    out = {}
    for run in runs:
        policy = gathering_policy(run, "--ppo")
        if policy.config.preference is None:
            raise ValueError(f"--ppo {run} is a GPB PPO run; standard PPO runs have --preference")
        out[tuple(policy.config.preference)] = policy
    return out


def gathering_policy(path, command: str):
    """``load_policy(path)`` for a command that needs a gathering environment."""
    from gpbppo.policy import load_policy

    return load_policy(path).require_gathering(command)


def cmd_eval(args: argparse.Namespace) -> int:
    from gpbppo.experiments import protocols

    def load_policy(path):
        return gathering_policy(path, f"gpbppo eval {args.protocol}")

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
    elif args.protocol == "infer":
        from gpbppo.experiments.inference import inference

        rows = inference(
            load_policy(args.run),
            _baselines(args.ppo),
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
    print(f"results written to {out}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from gpbppo.cli.scale import backend_from
    from gpbppo.experiments.reproduce import reproduce

    report = reproduce(
        args.experiment,
        args.out,
        args.budget,
        args.seed,
        progress=not args.quiet,
        backend=backend_from(args),
        eval_blocks=args.eval_blocks,
    )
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
