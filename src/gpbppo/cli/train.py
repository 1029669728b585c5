"""``gpbppo train`` and ``gpbppo quickstart``: their config options come from ``PPOConfig``.

The flags below set config fields under the names the README documents; every other field is
given with ``--set FIELD=VALUE`` (``cli.fields``' grammar) and listed under ``train --help``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from pathlib import Path

from gpbppo.cli.common import MAX_WEIGHTS, HelpFormatter, episodes, integer, nonnegative_int, seed
from gpbppo.cli.fields import add_config_option, fields_epilog, parse_overrides
from gpbppo.presets import ALIGNED, PRESETS, default_preset, preset_names

# config field -> its flag on `gpbppo train` (the others: --set FIELD=VALUE)
TRAIN_FLAGS = {
    "env_id": "--env",
    "rollout": "--rollout",
    "total_steps": "--steps",
    "preference": "--preference",
    "sampling": "--sampling",
    "num_envs": "--num-envs",
    "learning_rate": "--lr",
}


def one_blas_thread() -> None:
    """One OpenBLAS thread for the process, unless the user chose (``OPENBLAS_NUM_THREADS``):
    call it before JAX (and SciPy) are imported. Why: JAX's CPU LAPACK calls (the QRs of the
    orthogonal initialiser in ``PPO.init``) run on SciPy's OpenBLAS, whose idle threads spin
    against the trainer's; measured on the loaded 2-core machine, a network's initialisation
    took 0.9-2.7 s of CPU with the default threads and 0.03 s with one, with the same
    parameters bit for bit. Nothing else the trainer runs calls BLAS."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def cmd_train(args: argparse.Namespace) -> int:
    one_blas_thread()  # first: the imports below load JAX
    from gpbppo.envs.registry import is_gathering
    from gpbppo.files import run_lock
    from gpbppo.ppo.config import PPOConfig
    from gpbppo.preferences import format_preference, parse_preference
    from gpbppo.run_dir import claim_run_dir, load_run_config
    from gpbppo.training import train

    if args.resume is not None:
        run = _run_dir(args.resume, "--resume")
        config = load_run_config(run)
        print(
            f"resuming {run} ({config.env_id}, {config.total_steps:,} steps; the run's own "
            "config and seed are used)"
        )
        # the lock before the trackers, which write into the run directory too
        with run_lock(run), _trackers(args, run, config) as trackers:
            train(
                config,
                out=run,
                progress=not args.quiet,
                resume=True,
                **_eval_options(args),
                trackers=trackers,
                keep_every=args.keep_every,  # None: the run's own (its run.json)
            )
        print(f"done; checkpoint in {run / 'checkpoints'}")
        return 0
    if args.out is None:
        raise ValueError("give --out DIR for a new run, or --resume DIR to continue one")
    overrides = parse_overrides(args.set, flags=TRAIN_FLAGS | {"preset": "--preset"})
    # the flags given win over the preset's values (the flags' defaults are None: not given)
    flagged = {name: getattr(args, name) for name in TRAIN_FLAGS}
    flagged = {name: value for name, value in flagged.items() if value is not None}
    if "env_id" in flagged and is_gathering(flagged["env_id"]):
        flagged["env_id"] = flagged["env_id"].removesuffix("-v0")
    if "preference" in flagged:
        flagged["preference"] = tuple(float(v) for v in parse_preference(flagged["preference"]))
    # checked here without the environment; its length against the environment's objectives
    # once, where the trainer builds it (one environment per run)
    preset = args.preset or _default_preset(flagged.get("env_id", overrides.get("env_id")))
    config = PPOConfig.from_preset(preset, **flagged, **overrides).validate()
    env_id, preference = config.env_id, config.preference
    out = _run_dir(args.out, "--out")
    kind = f"standard PPO at {format_preference(preference)}" if preference else "GPB PPO"
    with run_lock(out):
        # refused (or, with --force, cleared) before the trackers open their logs in it
        claim_run_dir(out, config, args.seed, force=args.force)
        print(
            f"training {kind} on {env_id} for {config.total_steps:,} steps (preset "
            f"{config.preset}) -> {out}"
        )
        start = time.perf_counter()
        with _trackers(args, out, config) as trackers:
            train(
                config,
                seed=args.seed,
                out=out,
                progress=not args.quiet,
                trackers=trackers,
                **_eval_options(args),
                keep_every=args.keep_every or 0,
            )
    print(f"done in {time.perf_counter() - start:.0f}s; checkpoint in {out / 'checkpoints'}")
    return 0


def _default_preset(env_id) -> str:
    """The preset of a run that names none: the project's on a gathering grid (the default
    environment is one), the thesis' elsewhere (``presets.default_preset``)."""
    from gpbppo.envs.registry import is_gathering, resolve_env_id
    from gpbppo.ppo.config import PPOConfig

    try:  # a variant file registers its variant under its name
        gathering = is_gathering(resolve_env_id(PPOConfig().env_id if env_id is None else env_id))
    except ValueError:  # a bad id or file: the config's validation names it in one line
        gathering = False
    return default_preset(gathering)


def _run_dir(name: str, flag: str) -> Path:
    """A run directory named on the command line; an empty name (the current directory)
    is refused."""
    if not name.strip():
        raise ValueError(f"{flag} is empty; name a run directory (e.g. runs/NAME)")
    return Path(name)


def _eval_options(args: argparse.Namespace) -> dict:
    """``train``'s in-training evaluation: every ``--eval-every`` updates, HV and EUM at
    ``--eval-weights`` equally spaced preferences (``evaluation.mo.training_evaluation``)."""
    if args.eval_every < 0 or args.eval_weights < 1 or args.eval_episodes < 1:
        raise ValueError("--eval-every must be >= 0, --eval-weights and --eval-episodes >= 1")
    if not args.eval_every:
        return {}
    from gpbppo.evaluation.mo import training_evaluation

    return {
        "eval_every": args.eval_every,
        "evaluate": training_evaluation(args.eval_weights, args.eval_episodes),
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


def cmd_quickstart(args: argparse.Namespace) -> int:
    one_blas_thread()  # first: the imports below load JAX
    from gpbppo.cli.evaluate import QUALITY_NOTE, evaluation_rows, print_table
    from gpbppo.files import atomic_write_text
    from gpbppo.policy import load_policy
    from gpbppo.ppo.config import PPOConfig
    from gpbppo.preferences import SELECTED_PREFERENCES
    from gpbppo.training import train

    out = Path(args.out)
    config = PPOConfig.from_preset(
        default_preset(True),
        env_id="gather-2obj",
        total_steps=args.total_steps,
        learning_rate=args.learning_rate,
        num_envs=args.num_envs,
    )
    print(
        f"1/2 training GPB PPO on gather-2obj for {config.total_steps:,} steps "
        f"({config.num_envs} envs, preset {config.preset}, seed {args.seed}) -> {out}"
    )
    start = time.perf_counter()
    train(config, seed=args.seed, out=out, progress=not args.quiet, force=args.force)
    print(f"    trained in {time.perf_counter() - start:.0f}s")
    policy = load_policy(out)
    print(
        f"2/2 evaluating at the thesis' 10 preferences, {args.episodes} episodes each; "
        f"{QUALITY_NOTE}"
    )
    rows = evaluation_rows(
        policy, SELECTED_PREFERENCES[2], args.episodes, args.seed, False, progress=not args.quiet
    )
    print_table(rows)
    # the mean of the paired fractions: each preference's return over its own episodes' optimum
    fractions = [r["fraction_of_optimum"] for r in rows if r["fraction_of_optimum"] is not None]
    mean_frac = sum(fractions) / max(len(fractions), 1)
    print(
        f"mean return {sum(r['return_mean'] for r in rows) / len(rows):.2f}, "
        f"{100 * mean_frac:.1f}% of the optimum of the same episodes on average (the thesis "
        f"trains 9e6 steps; try `gpbppo train --steps 9e6`). Checkpoint: {out}"
    )
    atomic_write_text(out / "quickstart.json", json.dumps(rows, indent=2))
    return 0


def add_parsers(sub) -> None:
    """Add ``quickstart`` and ``train`` to the ``gpbppo`` subparsers."""
    q = sub.add_parser(
        "quickstart",
        help="train GPB PPO briefly on gather-2obj and evaluate it",
        description=f"Train GPB PPO on gather-2obj with the project's preset ({ALIGNED}; 10-45 "
        "minutes on 2 CPU cores) "
        "and print its return at the thesis' 10 preferences beside the exact optimum of the "
        "same episodes and the fraction of it reached.",
    )
    add_config_option(q, "total_steps", "--steps", default=500_000)
    add_config_option(q, "num_envs", "--num-envs")
    add_config_option(
        q,
        "learning_rate",
        "--lr",
        default=PRESETS[ALIGNED].values["learning_rate"],
        note=f"the {ALIGNED} preset's",
    )
    q.add_argument("--episodes", type=episodes(), default=500, help="episodes per preference")
    q.add_argument("--seed", type=seed, default=0)
    q.add_argument("--out", default="runs/quickstart", help="run directory")
    q.add_argument("--force", action="store_true", help="replace another run already in --out")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(func=cmd_quickstart)

    t = sub.add_parser(
        "train",
        help="train GPB PPO (or standard PPO with --preference)",
        description="Train GPB PPO; with --preference, standard PPO at that fixed "
        "preference (the same trainer).",
        epilog=fields_epilog(set(TRAIN_FLAGS)),
        formatter_class=HelpFormatter,
    )
    config = t.add_argument_group(
        "config (PPOConfig fields; the others with --set; the defaults shown are the thesis "
        "preset's, and a flag given wins over --preset)"
    )
    config.add_argument(
        "--preset",
        default=None,
        choices=preset_names(),
        help="the config to start from: "
        + "; ".join(f"{p.name}: {p.description}" for p in PRESETS.values())
        + f" (default: {default_preset(True)} on the gathering grids, {default_preset(False)} "
        "on other environments)",
    )
    for name, flag in TRAIN_FLAGS.items():
        if name == "preference":  # parsed by the command: it needs the env's objectives
            add_config_option(config, name, flag, raw=True, metavar="W1,W2,...")
        else:
            add_config_option(config, name, flag)
    # not given: None, so that the preset's value applies (``cmd_train``)
    t.set_defaults(**dict.fromkeys(TRAIN_FLAGS))
    config.add_argument(
        "--set",
        action="append",
        metavar="FIELD=VALUE",
        help="any other config field, e.g. --set gamma=0.99 --set mlp_features=[64,64] "
        "(repeatable; the fields, their types and defaults are listed below)",
    )
    t.add_argument("--seed", type=seed, default=0, help="seed of the run")
    t.add_argument(
        "--out",
        default=None,
        help="run directory of a new run (e.g. runs/NAME); refused if it holds another run",
    )
    t.add_argument(
        "--force",
        action="store_true",
        help="with --out: replace the run already there (its run.json, metrics, checkpoints "
        "and tracker logs are deleted first)",
    )
    t.add_argument(
        "--resume",
        default=None,
        metavar="RUN",
        help="continue the run in this directory from its newest checkpoint",
    )
    t.add_argument(
        "--track",
        action="append",
        choices=["tensorboard", "wandb"],
        help="also log to TensorBoard (RUN/tensorboard) and/or Weights & Biases (RUN/wandb); "
        "repeatable",
    )
    t.add_argument("--wandb-project", default="gpbppo", help="W&B project name")
    t.add_argument(
        "--wandb-mode",
        choices=["offline", "online", "disabled"],
        default="offline",
        help="W&B mode: offline by default (sync later with `wandb sync`)",
    )
    t.add_argument(
        "--eval-every",
        type=nonnegative_int,
        default=0,
        metavar="UPDATES",
        help="evaluate every this many updates and log eval/hypervolume and eval/eum (0: off)",
    )
    t.add_argument(
        "--eval-weights",
        type=integer(1, MAX_WEIGHTS),
        default=32,
        help="equally spaced weights per evaluation",
    )
    t.add_argument("--eval-episodes", type=episodes(), default=5, help="episodes per weight")
    t.add_argument(
        "--keep-every",
        type=integer(0, 10**12, "a number of steps >= 0"),
        default=None,
        metavar="STEPS",
        help="besides the newest checkpoints, keep one every this many steps (from step 0), "
        "for a learning curve (`gpbppo eval curve`); recorded in run.json, so --resume keeps "
        "doing it; 0: none (default)",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)
