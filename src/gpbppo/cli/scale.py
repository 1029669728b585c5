"""``gpbppo sweep`` and the backend options shared with ``gpbppo reproduce``."""

from __future__ import annotations

import argparse


def add_backend_options(parser: argparse.ArgumentParser, positive_int) -> None:
    """``--backend``, ``--address``, resources per task and retries."""
    g = parser.add_argument_group("where the tasks run")
    g.add_argument(
        "--backend",
        choices=["auto", "ray", "local"],
        default="auto",
        help="ray: an embedded local Ray instance, or the cluster at --address (needs "
        'pip install "gpbppo[ray]"); local: in this process, one task after another; '
        "auto (default): ray if it is installed, else local",
    )
    g.add_argument("--address", default=None, help="join this Ray cluster (e.g. HEAD_IP:6379)")
    g.add_argument("--num-cpus", type=positive_int, default=None, help="CPUs of an embedded Ray")
    g.add_argument("--cpus-per-task", type=float, default=1.0)
    g.add_argument("--gpus-per-task", type=float, default=0.0, help="e.g. 0.5 to share a GPU")
    g.add_argument("--retries", type=int, default=2, help="retries of a failing task")


def backend_from(args: argparse.Namespace):
    from gpbppo.scale.runner import make_backend

    if args.retries < 0:
        raise ValueError(f"--retries must be >= 0, got {args.retries}")
    if args.cpus_per_task <= 0 or args.gpus_per_task < 0:
        raise ValueError("--cpus-per-task must be > 0 and --gpus-per-task >= 0")
    if args.backend == "local" and args.address:
        raise ValueError("--address joins a Ray cluster; it needs --backend ray")
    return make_backend(
        args.backend,
        address=args.address,
        num_cpus=args.num_cpus,
        cpus_per_task=args.cpus_per_task,
        gpus_per_task=args.gpus_per_task,
        retries=args.retries,
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    from gpbppo.scale.sweep import parse_grid, sweep

    grid = parse_grid(args.grid or [])
    base = parse_grid(args.set or [])
    base = {k: v[0] for k, v in base.items()}
    backend = backend_from(args)
    summary = sweep(
        args.env,
        args.steps,
        grid,
        args.seeds,
        args.out,
        backend,
        episodes=args.episodes,
        seeds_per_task=args.seeds_per_task,
        base=base,
        progress=not args.quiet,
    )
    for p in summary["points"]:
        fraction = p["fraction_of_ceiling"]
        print(
            f"{p['point']:<40} {p['seeds']} seeds: return {p['mean_return']:.3f} ± "
            f"{p['std_return']:.3f}" + (f" ({fraction:.1%} of the ceiling)" if fraction else "")
        )
    if summary["skipped"]:
        print(f"{len(summary['skipped'])} task(s) already done, skipped")
    for name, error in summary["failed"].items():
        print(f"FAILED {name}: {error}")
    print(f"results in {args.out}/sweep.csv and sweep.json")
    return 1 if summary["failed"] else 0


def add_parser(sub, positive_int, seed) -> None:
    s = sub.add_parser(
        "sweep",
        help="train and evaluate a grid of config values x seeds (Ray or in process)",
        description="Train every point of a grid of config values at every seed and "
        "evaluate it at the selected preferences; each block of seeds is one task (one "
        "vmapped program), run on Ray (embedded by default) or in process. Finished tasks "
        "are skipped on a rerun; a task that fails after its retries is reported by name.",
    )
    s.add_argument("--env", default="gather-2obj")
    s.add_argument("--steps", type=positive_int, default=500_000, help="steps per run")
    s.add_argument(
        "--grid",
        action="append",
        metavar="NAME=V1,V2",
        help="a config field and its values (repeatable; the grid is their product)",
    )
    s.add_argument(
        "--set", action="append", metavar="NAME=V", help="a config value for every point"
    )
    s.add_argument("--seeds", type=seed, nargs="+", default=[0])
    s.add_argument("--seeds-per-task", type=positive_int, default=None)
    s.add_argument("--episodes", type=positive_int, default=200, help="per selected preference")
    s.add_argument("--out", required=True, help="sweep directory")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_options(s, positive_int)
    s.set_defaults(func=cmd_sweep)
