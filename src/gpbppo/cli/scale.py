"""``gpbppo sweep``, ``gpbppo sweep-report`` and the backend options shared with
``gpbppo reproduce``.

A sweep's ``--grid FIELD=V1,V2`` and ``--set FIELD=VALUE`` read each value with the grammar of
``gpbppo train --set`` (``cli.fields``).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from gpbppo.cli.common import HelpFormatter, episodes, integer, number, seed
from gpbppo.cli.fields import (
    add_config_option,
    config_field,
    fields_epilog,
    parse_overrides,
    parse_value,
    split_assignment,
    split_values,
)
from gpbppo.presets import preset_names

# config field -> its flag on `gpbppo sweep`; neither can be swept or given with --set
SWEEP_FLAGS = {"env_id": "--env", "total_steps": "--steps"}
# fields that `--grid` refuses: a sweep point is one config of GPB PPO or of one standard PPO
NOT_SWEPT = {"preference"}


def parse_grid(items: list[str] | None) -> dict[str, list]:
    """``["learning_rate=1e-3,3e-4", "mlp_features=[64,64],[32]"]`` -> ``{"learning_rate":
    [0.001, 0.0003], "mlp_features": [(64, 64), (32,)]}``; each value read as ``--set`` reads
    it, refusals on one line."""
    grid: dict[str, list] = {}
    for item in items or []:
        name, text = split_assignment(item, "--grid")
        config_field(name, "--grid")
        if name in SWEEP_FLAGS or name in NOT_SWEPT:
            own = f" (give it with {SWEEP_FLAGS[name]})" if name in SWEEP_FLAGS else ""
            raise ValueError(f"--grid {name}: {name} cannot be swept{own}")
        if not text.strip():
            raise ValueError(f"--grid takes FIELD=V1,V2,... with a config field, got {item!r}")
        if name in grid:
            raise ValueError(f"--grid {name}: {name} appears twice in --grid")
        grid[name] = [parse_value(name, value, "--grid") for value in split_values(text)]
    return grid


def add_backend_options(parser: argparse.ArgumentParser) -> None:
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
    g.add_argument(
        "--num-cpus", type=integer(1, 4096), default=None, help="CPUs of an embedded Ray"
    )
    g.add_argument("--cpus-per-task", type=number(0.0, 4096.0, low_open=True), default=1.0)
    g.add_argument(
        "--gpus-per-task", type=number(0.0, 64.0), default=0.0, help="e.g. 0.5 to share a GPU"
    )
    g.add_argument("--retries", type=integer(0, 100), default=2, help="retries of a failing task")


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
    from gpbppo.preferences import parse_preference
    from gpbppo.scale.sweep import sweep

    grid = parse_grid(args.grid)
    base = parse_overrides(args.set, flags=SWEEP_FLAGS | {"preset": "--preset"})
    preferences = [parse_preference(p).tolist() for p in args.preference or []] or None
    backend = backend_from(args)
    summary = sweep(
        args.env_id,
        args.total_steps,
        grid,
        args.seeds,
        args.out,
        backend,
        episodes=args.episodes,
        seeds_per_task=args.seeds_per_task,
        base=base,
        progress=not args.quiet,
        preferences=preferences,
        preset=args.preset,
    )
    for p in summary["points"]:
        if p.get("mean_fraction") is not None:  # the gathering grids: the paired optimum
            quality = (
                f" ({_with_spread(p, 'mean_fraction')} of the optimum of the same episodes on "
                f"average, {_with_spread(p, 'min_fraction')} at the worst preference)"
            )
        else:
            fraction = p["fraction_of_ceiling"]
            quality = f" ({fraction:.1%} of the ceiling)" if fraction else ""
        print(
            f"{p['point']:<40} {p['seeds']} seeds: return {p['mean_return']:.3f} ± "
            f"{p['std_return']:.3f}" + quality
        )
    if summary["skipped"]:
        print(f"{len(summary['skipped'])} task(s) already done, skipped")
    for name, error in summary["failed"].items():
        print(f"FAILED {name}: {error}")
    print(f"results in {args.out}/sweep.csv and sweep.json")
    return 1 if summary["failed"] else 0


def _with_spread(point: dict, column: str) -> str:
    """``"96.1% ± 0.4%"``: a sweep point's mean over seeds of ``column`` and its std."""
    std = point.get(f"{column}_std")
    return f"{point[column]:.1%}" + (f" ± {std:.1%}" if std is not None else "")


def _report_command(args: argparse.Namespace) -> str:
    """The ``gpbppo sweep-report`` command of ``args``; its ``--note`` lines are the report's
    opening paragraphs, so they are named rather than repeated."""
    parts = ["gpbppo", "sweep-report", *args.dirs, "--out", args.out]
    if args.baseline:
        parts += ["--baseline", args.baseline]
    for arm, against in args.versus or []:
        parts += ["--versus", arm, against]
    parts += ["--title", args.title]
    command = shlex.join(parts)
    return command + (f"  # and {len(args.note)} --note (the opening lines)" if args.note else "")


def cmd_sweep_report(args: argparse.Namespace) -> int:
    from gpbppo.scale.sweep_report import write_sweep_report

    path = write_sweep_report(
        [Path(d) for d in args.dirs],
        Path(args.out),
        title=args.title,
        baseline=args.baseline,
        notes=args.note,
        command=_report_command(args),
        versus=dict(args.versus or []),
    )
    print(f"report: {path}")
    return 0


def add_parser(sub) -> None:
    """Add ``sweep`` and ``sweep-report`` to the ``gpbppo`` subparsers."""
    s = sub.add_parser(
        "sweep",
        help="train and evaluate a grid of config values x seeds (Ray or in process)",
        description="Train every point of a grid of config values at every seed and "
        "evaluate it at the selected preferences; each block of seeds is one task (one "
        "vmapped program), run on Ray (embedded by default) or in process. Finished tasks "
        "are skipped on a rerun and a task killed part-way goes on from its runs' "
        "checkpoints; a task that fails after its retries is reported by name.",
        epilog=fields_epilog(
            set(SWEEP_FLAGS), "config fields for --grid FIELD=V1,V2,... and --set FIELD=VALUE:"
        ),
        formatter_class=HelpFormatter,
    )
    add_config_option(s, "env_id", "--env")
    add_config_option(s, "total_steps", "--steps", default=500_000, note="steps per run")
    s.add_argument(
        "--grid",
        action="append",
        metavar="FIELD=V1,V2",
        help="a config field and its values, e.g. --grid learning_rate=1e-3,3e-4 --grid "
        "mlp_features=[64,64],[32] (repeatable; the grid is their product)",
    )
    s.add_argument(
        "--set",
        action="append",
        metavar="FIELD=VALUE",
        help="a config value for every point, e.g. --set conv_features=16x16 (repeatable)",
    )
    s.add_argument("--seeds", type=seed, nargs="+", default=[0])
    s.add_argument("--seeds-per-task", type=integer(1, 1024), default=None)
    s.add_argument(
        "--preset",
        default="thesis",
        choices=preset_names(),
        help="the config every point starts from (default: thesis)",
    )
    s.add_argument(
        "--preference",
        action="append",
        metavar="W1,W2,...",
        help="evaluate every run at this preference (repeatable; default: the selected "
        "preferences of docs/spec.md §4.2)",
    )
    s.add_argument("--episodes", type=episodes(), default=200, help="per preference")
    s.add_argument("--out", required=True, help="sweep directory")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_options(s)
    s.set_defaults(func=cmd_sweep)

    r = sub.add_parser(
        "sweep-report",
        help="one table with confidence intervals of the arms of finished sweeps",
        description="Write OUT/report.md, OUT/arms.csv and OUT/figures/ from the sweep.json "
        "and sweep.csv of one or more sweeps: per arm (a grid point), over its seeds, the "
        "mean and 95% t interval of the paired fraction of the optimum (on average, at the "
        "worst preference, at each one) and the items of objectives a preference gives no "
        "weight; each arm against a baseline, its own with --versus (Welch's t-test, "
        "Holm-adjusted); the commands.",
        formatter_class=HelpFormatter,
    )
    r.add_argument("dirs", nargs="+", metavar="DIR", help="sweep directories (--out of sweep)")
    r.add_argument("--out", required=True, help="report directory")
    r.add_argument("--title", default="Ablation")
    r.add_argument(
        "--baseline",
        default=None,
        metavar="ARM",
        help="the arm the others are compared with (default: the first); with several "
        "sweeps an arm is FOLDER/POINT",
    )
    r.add_argument(
        "--versus",
        nargs=2,
        action="append",
        metavar=("ARM", "BASELINE"),
        help="compare ARM with BASELINE instead of --baseline (an arm that changes one thing "
        "of another arm; repeatable)",
    )
    r.add_argument("--note", action="append", help="a paragraph under the title (repeatable)")
    r.set_defaults(func=cmd_sweep_report)
