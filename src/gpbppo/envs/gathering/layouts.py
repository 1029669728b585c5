"""ASCII layouts, region maps and the thesis presets (Table 5.1) as plain data.

Layout characters: ``.`` free cell, ``#`` wall, ``A`` the agent, ``1``..``9`` an item of that
objective (1-based). Region maps use one digit per cell (0-based region index). The preference
each preset region favours is the region shift's scenario data (``REGION_PREFERENCES``), kept
out of the environment's ``GatheringSpec``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WALL, FREE, AGENT = "#", ".", "A"
VERSION = "v0"  # of the presets' ids: ``gather-2obj-v0`` (the bare name is its alias)


def _rows(text: str | list[str]) -> list[str]:
    lines = text.splitlines() if isinstance(text, str) else list(text)
    rows = [line.strip() for line in lines if line.strip()]
    if not rows:
        raise ValueError("layout is empty")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise ValueError(
            f"layout rows have different lengths {sorted(widths)}; expected a rectangle"
        )
    return rows


def parse_walls(text: str | list[str]) -> np.ndarray:
    """Wall mask ``(H, W)`` bool of an ASCII layout (anything but ``#`` is free)."""
    return np.array([[c == WALL for c in row] for row in _rows(text)], dtype=bool)


def parse_layout(text: str | list[str]) -> tuple[np.ndarray, tuple[int, int] | None, np.ndarray]:
    """Parse a full ASCII scene into ``(walls (H, W) bool, agent (row, col) | None, items (H, W))``.

    ``items`` holds 0 for an empty cell and ``k`` (1-based objective) for an item.
    """
    rows = _rows(text)
    walls = np.zeros((len(rows), len(rows[0])), dtype=bool)
    items = np.zeros(walls.shape, dtype=np.int32)
    agent = None
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch == WALL:
                walls[r, c] = True
            elif ch == AGENT:
                if agent is not None:
                    raise ValueError("layout has more than one agent 'A'")
                agent = (r, c)
            elif ch.isdigit() and ch != "0":
                items[r, c] = int(ch)
            elif ch != FREE:
                raise ValueError(f"unknown layout character {ch!r} at row {r}, column {c}")
    return walls, agent, items


def parse_regions(text: str | list[str]) -> np.ndarray:
    """Region index map ``(H, W)`` int32 from rows of digits."""
    rows = _rows(text)
    for r, row in enumerate(rows):
        if not row.isdigit():
            raise ValueError(f"region map row {r} ({row!r}) must contain digits only")
    return np.array([[int(c) for c in row] for row in rows], dtype=np.int32)


def vertical_bands(height: int, width: int, num_regions: int) -> np.ndarray:
    """Region map ``(H, W)`` splitting the columns into ``num_regions`` bands, left to right."""
    cols = (np.arange(width) * num_regions) // width
    return np.broadcast_to(cols, (height, width)).astype(np.int32).copy()


@dataclass(frozen=True)
class GatheringSpec:
    """Everything that defines a gathering variant; ``gpbppo.make`` builds env + params from it."""

    height: int
    width: int
    num_objectives: int
    items_per_objective: int
    max_steps: int
    walls: tuple[str, ...] | None = None
    region_map: tuple[str, ...] | None = None
    description: str = ""
    observe_time: bool = False
    """Add the time-to-go plane and make the horizon terminal (``GatheringEnv.time_horizon``);
    False in the thesis' presets."""


def _one_hot_regions(num_objectives: int) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(i == k) for i in range(num_objectives)) for k in range(num_objectives))


def _bands_text(height: int, width: int, num_regions: int) -> tuple[str, ...]:
    bands = vertical_bands(height, width, num_regions)
    return tuple("".join(str(v) for v in row) for row in bands)


PRESETS: dict[str, GatheringSpec] = {
    "gather-2obj": GatheringSpec(
        height=8,
        width=8,
        num_objectives=2,
        items_per_objective=6,
        max_steps=25,
        region_map=_bands_text(8, 8, 2),
        description="Experiment 1: 8x8, 2 objectives x 6 items, T=25; left half [1,0], right [0,1]",
    ),
    "gather-3obj": GatheringSpec(
        height=10,
        width=10,
        num_objectives=3,
        items_per_objective=6,
        max_steps=40,
        region_map=_bands_text(10, 10, 3),
        description="Experiment 2: 10x10, 3 objectives x 6 items, T=40; 3 vertical bands",
    ),
}

# the preference each preset's region favours (region r: objective r), ``(R, K)`` per preset
REGION_PREFERENCES: dict[str, tuple[tuple[float, ...], ...]] = {
    "gather-2obj": _one_hot_regions(2),
    "gather-3obj": _one_hot_regions(3),
}
