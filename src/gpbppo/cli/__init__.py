"""``gpbppo`` command line: quickstart, train, evaluate, play, eval, record, infer, align,
explore, sweep, reproduce, report.

Every error a user can cause (bad preference, unknown env, missing or corrupt checkpoint,
bad flag value) ends in one line on stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import sys

from gpbppo.cli.parser import build_parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from gpbppo.scale.runner import TasksFailed  # after parsing: --help needs none of it

    try:
        return args.func(args)
    except (ValueError, OSError, TasksFailed) as err:  # CheckpointError is a ValueError
        print(f"gpbppo {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
