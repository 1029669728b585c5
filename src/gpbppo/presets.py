"""Named starting points for a ``PPOConfig`` (``gpbppo train --preset NAME``).

A preset is a set of field values over ``PPOConfig``'s defaults; the fields a command or caller
sets explicitly win over it. The config records the preset it started from
(``PPOConfig.preset``), so ``run.json`` and every checkpoint header name it.

``thesis``: exactly Table A.1 and the thesis' architecture, i.e. ``PPOConfig``'s own defaults
(docs/spec.md §3); the default of ``gpbppo reproduce`` so that the reproduction stays faithful.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

THESIS = "thesis"


@dataclass(frozen=True)
class Preset:
    """A named set of config values.

    Attributes:
        name: what ``--preset`` takes and ``PPOConfig.preset`` records.
        values: ``{field: value}`` over ``PPOConfig``'s defaults (empty: the defaults).
        description: one line for ``--help`` and the docs: what differs from the thesis, why.
    """

    name: str
    values: dict[str, Any] = field(default_factory=dict)
    description: str = ""


PRESETS: dict[str, Preset] = {
    THESIS: Preset(THESIS, {}, "Table A.1 and the thesis' architecture, unchanged"),
}


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ``ValueError`` listing the known ones otherwise."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(preset_names())})") from None


__all__ = ["PRESETS", "THESIS", "Preset", "get_preset", "preset_names"]
