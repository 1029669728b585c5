"""``gpbppo reproduce`` (a thesis experiment end to end) and ``gpbppo report`` (its report
redrawn from the results files)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gpbppo.cli.common import integer, seed
from gpbppo.cli.scale import add_backend_options, backend_from


def cmd_reproduce(args: argparse.Namespace) -> int:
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


def add_parsers(sub) -> None:
    """Add ``reproduce`` and ``report`` to the ``gpbppo`` subparsers."""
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
    r.add_argument("--seed", type=seed, default=0)
    r.add_argument(
        "--eval-blocks",
        type=integer(1, 5151),  # at most one task per preference of the 3-objective grid
        default=1,
        help="split the front's 0.01-grid evaluation into this many tasks",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    add_backend_options(r)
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
