"""``gpbppo`` command line: quickstart, train, evaluate, play, eval, record, infer, align,
explore, sweep, reproduce, report.

Every error a user can cause (bad preference, unknown env, missing or corrupt checkpoint,
bad flag value) ends in one line on stderr and exit status 2, without a traceback. Every
command uses JAX's persistent compilation cache (``gpbppo.compilation_cache``).
"""

from __future__ import annotations

import sys

from gpbppo.cli.parser import build_parser


def main(argv: list[str] | None = None) -> int:
    """Run ``gpbppo ARGV`` (default: ``sys.argv[1:]``) and return its exit status."""
    from gpbppo._version import __version__  # the foundation module alone: no JAX

    parser = build_parser()
    parser.add_argument("--version", action="version", version=f"gpbppo {__version__}")
    args = parser.parse_args(argv)
    from gpbppo.compilation_cache import enable as enable_compilation_cache
    from gpbppo.scale.runner import TasksFailed  # after parsing: --help needs none of it

    # before any command compiles: a second run of the same work loads its programs from
    # the user's cache folder instead of compiling them (GPBPPO_COMPILATION_CACHE=0: off)
    enable_compilation_cache()
    try:
        return args.func(args)
    except (ValueError, OSError, TasksFailed) as err:  # CheckpointError is a ValueError
        print(f"gpbppo {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
