"""``gpbppo`` command line: quickstart, train, evaluate, play, eval, record, infer, align,
explore, sweep, reproduce, report.

Every error a user can cause (a bad number or preference, an unknown env, a missing, corrupt
or hostile file, a run directory held by another trainer, a training that diverged, a request
the machine cannot hold) ends in one line on stderr and exit status 2, without a traceback:
argparse's own errors (``parser.Parser``) and the ``expected_errors()`` a command raises;
warnings (a corrupt newest checkpoint skipped) are one line each too.
Anything else is a bug: its traceback is shown, with a line asking to report it (exit 1).
Every command uses JAX's persistent compilation cache (``gpbppo.compilation_cache``).
"""

from __future__ import annotations

import sys
import traceback
import warnings

from gpbppo.cli.parser import build_parser


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exception classes that mean a bad input or a refused request, not a bug: imported
    after parsing (``--help`` and argument errors need no JAX)."""
    from gpbppo.scale.runner import TasksFailed
    from gpbppo.training import TrainingDiverged

    # ValueError covers CheckpointError, FileFormatError, RunLocked, RunDirError and the
    # unknown-environment errors; OSError a file that cannot be read or written
    return (ValueError, OSError, TasksFailed, TrainingDiverged)


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())  # a message is one line, whatever it holds
    return text or type(err).__name__


def _warning_printer(command: str):
    """``warnings.showwarning`` printing one line (``gpbppo CMD: warning: ...``), not
    Python's two (the message, then the source line that warned)."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{command}: warning: {_one_line(message)}", file=sys.stderr)

    return show


def main(argv: list[str] | None = None) -> int:
    """Run ``gpbppo ARGV`` (default: ``sys.argv[1:]``) and return its exit status."""
    from gpbppo._version import __version__  # the foundation module alone: no JAX

    parser = build_parser()
    parser.add_argument("--version", action="version", version=f"gpbppo {__version__}")
    args = parser.parse_args(argv)
    from gpbppo.compilation_cache import enable as enable_compilation_cache

    expected = expected_errors()
    command = f"gpbppo {args.command}"
    # before any command compiles: a second run of the same work loads its programs from
    # the user's cache folder instead of compiling them (GPBPPO_COMPILATION_CACHE=0: off)
    enable_compilation_cache()
    try:
        with warnings.catch_warnings():  # restores the printer for in-process callers
            warnings.showwarning = _warning_printer(command)
            return args.func(args)
    except expected as err:
        print(f"{command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except MemoryError as err:
        detail = f" ({_one_line(err)})" if str(err) else ""
        print(
            f"{command}: error: not enough memory for this request{detail}; ask for fewer "
            "episodes, preferences or a coarser grid",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:  # a bug: the traceback is what a report needs
        traceback.print_exc()
        print(
            f"{command}: internal error (a bug, not a bad input) in gpbppo {__version__}; "
            "please report it with the command line and the traceback above",
            file=sys.stderr,
        )
        return 1
