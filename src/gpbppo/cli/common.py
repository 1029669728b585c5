"""What several ``gpbppo`` commands share: argument types, the help layout, loading a run.

The argument types are the one place numbers from the command line are checked: finite, in
range (the range in the message), and within what the machine can hold (the memory guards
below), so a bad number is an argparse error naming the option, never a traceback later.

Nothing here imports JAX at module level: the parser is built from these on every call,
``--help`` included.
"""

from __future__ import annotations

import argparse
import math
import re
import textwrap

# JAX keys are 32-bit: PRNGKey(2**32) is PRNGKey(0), so a larger seed would alias a smaller one
MAX_SEED = 2**32 - 1
MAX_INT = 2**31 - 1  # what JAX's int32 counters and shapes hold
# memory guards: the most episodes one command plays per preference. An evaluation keeps a key,
# a preference and a reward vector per episode (about 64 bytes), so 10 preferences x 100,000
# episodes is about 64 MB; the grid protocols (5151 preferences for three objectives) get less.
MAX_EPISODES = 100_000
MAX_GRID_EPISODES = 10_000
MAX_WEIGHTS = 10_000  # equally spaced weights (pymoo's Riesz energy is quadratic in them)
# --rollout-improvement, on `evaluate` and the protocols that play a gathering grid's episodes
ROLLOUT_IMPROVEMENT_HELP = (
    "gathering grids: before each action, try every action, follow it with the greedy policy to "
    "the horizon (simulated in JAX) and take the best: one exact step of policy improvement, "
    "never worse than --greedy on an episode, at about 8 x 12 times the network passes on "
    "gather-2obj (docs/spec.md §5.5)"
)


def _number(text: str) -> float:
    """``text`` as a float, or ``ValueError`` (also for ``1e400``, which ``float`` makes inf)."""
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def integer(low: int, high: int, what: str | None = None):
    """An argparse type: an integer in ``[low, high]`` written ``500``, ``5e2`` or ``5_000``;
    refuses fractions, ``inf``, ``nan`` and numbers out of range with the range in the
    message (``what`` describes the value instead of "an integer")."""
    described = what or (
        "a positive integer" if low == 1 else "a non-negative integer" if low == 0 else "an integer"
    )

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            try:
                number = _number(text)
            except (ValueError, OverflowError):
                number = None
            if number is None or number != int(number):
                raise argparse.ArgumentTypeError(
                    f"expected {described} in [{low}, {high}], got {text!r}"
                ) from None
            value = int(number)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"expected {described} in [{low}, {high}], got {text!r}"
            )
        return value

    parse.__name__ = "integer"  # argparse names the type in its own messages
    return parse


def number(low: float, high: float, low_open: bool = False, high_open: bool = False):
    """An argparse type: a finite number in the interval ``[low, high]`` (``(`` or ``)`` where
    open); refuses ``nan``, ``inf`` and ``1e400``."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def parse(text: str) -> float:
        try:
            value = _number(text)
        except (ValueError, OverflowError):
            value = None
        if (
            value is None
            or value < low
            or value > high
            or (low_open and value == low)
            or (high_open and value == high)
        ):
            raise argparse.ArgumentTypeError(f"expected a number in {interval}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def finite_vector(text: str) -> str:
    """An argparse type: comma-separated finite numbers such as ``0,-25`` (the text is kept
    for the command, which knows how many it needs)."""
    try:
        [_number(item) for item in text.split(",")]
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated finite numbers such as 0,-25, got {text!r}"
        ) from None
    return text


def word_or_number(words: tuple[str, ...], low: float, high: float):
    """An argparse type: one of ``words`` (any case) or a number in ``[low, high]``; the text
    is returned (lower-cased) for the command to interpret."""
    as_number = number(low, high)

    def parse(text: str) -> str:
        if text.strip().lower() in words:
            return text.strip().lower()
        try:
            as_number(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(
                f"expected {', '.join(words)} or a number in [{low:g}, {high:g}], got {text!r}"
            ) from None
        return text

    parse.__name__ = "word_or_number"
    return parse


positive_int = integer(1, MAX_INT)
nonnegative_int = integer(0, MAX_INT)
seed = integer(0, MAX_SEED, "a seed")
port = integer(1, 65_535, "a TCP port")


def episodes(limit: int = MAX_EPISODES):
    """An argparse type: a number of episodes per preference, at most ``limit``."""
    return integer(1, limit, "a number of episodes")


class HelpFormatter(argparse.HelpFormatter):
    """argparse's layout, except that in a description or epilog a line starting with two
    spaces is a list item: it keeps its own line, wrapped with a hanging indent (the config
    fields listed under ``train --help``)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        blocks: list[str] = []
        paragraph: list[str] = []

        def flush() -> None:
            if paragraph:
                joined = re.sub(r"\s+", " ", " ".join(paragraph)).strip()
                blocks.append(
                    textwrap.fill(joined, width, initial_indent=indent, subsequent_indent=indent)
                )
                paragraph.clear()

        for line in text.splitlines():
            if line.startswith("  "):
                flush()
                blocks.append(
                    textwrap.fill(
                        line.strip(),
                        width,
                        initial_indent=indent + "  ",
                        subsequent_indent=indent + "      ",
                    )
                )
            else:
                paragraph.append(line)
        flush()
        return "\n".join(blocks)


def percent(fraction: float | None, se: float | None = None) -> str:
    """``fraction`` (± ``se``) as a percentage with one decimal; "-" for None."""
    if fraction is None:
        return "-"
    return f"{100 * fraction:.1f}" + ("" if se is None else f" ± {100 * se:.1f}")


def gathering_policy(path, command: str, symmetry: str | None = None):
    """``load_policy(path)`` for a command that needs a gathering environment, averaged over
    ``symmetry`` where given (``Policy.with_symmetry``)."""
    from gpbppo.policy import load_policy

    return load_policy(path).require_gathering(command).with_symmetry(symmetry)


def add_symmetry_argument(parser) -> None:
    """``--symmetry``: evaluate the run's parameters in the network averaged over the grid's
    symmetries (``PPOConfig.symmetry``), the run's own when not given."""

    def symmetry(text: str) -> str:
        # imported when parsing, not when building the parser (which imports no JAX)
        from gpbppo.networks import check_symmetry

        try:
            return check_symmetry(text, "--symmetry")
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parser.add_argument(
        "--symmetry",
        type=symmetry,
        default=None,
        metavar="{none,flips,dihedral}",
        help="gathering grids: average the network's outputs over the grid's symmetries "
        "(flips: the mirrorings and the half turn; dihedral: also the quarter turns, square "
        "grids): test-time averaging of the run's parameters, the network then equivariant "
        "(|G| times the compute; default: the run's own, none unless trained with it)",
    )


__all__ = [
    "MAX_EPISODES",
    "MAX_GRID_EPISODES",
    "MAX_SEED",
    "MAX_WEIGHTS",
    "HelpFormatter",
    "add_symmetry_argument",
    "episodes",
    "finite_vector",
    "gathering_policy",
    "integer",
    "nonnegative_int",
    "number",
    "percent",
    "port",
    "positive_int",
    "seed",
    "word_or_number",
]
