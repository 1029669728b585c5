"""What several ``gpbppo`` commands share: argument types, the help layout, loading a run.

Nothing here imports JAX at module level: the parser is built from these on every call,
``--help`` included.
"""

from __future__ import annotations

import argparse
import re
import textwrap


def positive_int(text: str) -> int:
    """An argparse type: ``"500"`` or ``"5e2"`` -> 500; refuses 0, negatives, fractions."""
    try:
        value = int(float(text))
    except (ValueError, OverflowError) as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from err
    if value < 1 or value != float(text):
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An argparse type: a non-negative integer seed."""
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from err
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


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


def gathering_policy(path, command: str):
    """``load_policy(path)`` for a command that needs a gathering environment."""
    from gpbppo.policy import load_policy

    return load_policy(path).require_gathering(command)


__all__ = ["HelpFormatter", "gathering_policy", "nonnegative_int", "positive_int"]
