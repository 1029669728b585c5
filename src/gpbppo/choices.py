"""The one check for an option that must be one of a fixed set of names, so that every module
refuses a bad one with the same line: ``NAME must be one of A, B, got 'X'``."""

from __future__ import annotations

from collections.abc import Iterable


def check_choice(value: str, choices: Iterable[str], name: str) -> str:
    """``value`` if it is one of ``choices`` (a tuple, or a mapping's keys), else
    ``ValueError`` naming ``name`` and the choices in their order."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


__all__ = ["check_choice"]
