"""Host-side rendering of gathering states: text for terminals, RGB arrays for images/GIFs.

The functions read ``state.items``, ``state.agent_pos``, ``params.walls`` and
``params.region_map`` as arrays, so JAX's ``EnvState``/``EnvParams`` and the NumPy twin's
plain arrays render alike; no JAX is imported (the Gymnasium face renders with it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gpbppo.envs.gathering.types import EnvParams, EnvState

# one colour per objective (up to 9), then wall / free / agent colours
OBJECTIVE_COLOURS = np.array(
    [
        [214, 137, 16],  # 1: boxes (orange)
        [52, 120, 246],  # 2: water bottles (blue)
        [46, 160, 67],  # 3: wood (green)
        [163, 73, 164],
        [220, 50, 47],
        [0, 150, 150],
        [120, 120, 0],
        [100, 100, 100],
        [250, 120, 180],
    ],
    dtype=np.uint8,
)
WALL_COLOUR = np.array([60, 60, 60], np.uint8)
FREE_COLOUR = np.array([245, 245, 240], np.uint8)
AGENT_COLOUR = np.array([20, 20, 20], np.uint8)
REGION_TINTS = np.array([[255, 235, 235], [235, 240, 255], [235, 255, 235], [255, 255, 225]])


def render_text(state: EnvState, params: EnvParams) -> str:
    """The grid as text: ``#`` wall, ``.`` free, ``A`` agent, digits for items (1-based)."""
    walls = np.asarray(params.walls)
    items = np.asarray(state.items)
    agent = tuple(int(v) for v in np.asarray(state.agent_pos))
    lines = []
    for r in range(walls.shape[0]):
        row = []
        for c in range(walls.shape[1]):
            if (r, c) == agent:
                row.append("A")
            elif walls[r, c]:
                row.append("#")
            elif items[r, c] > 0:
                row.append(str(int(items[r, c])))
            else:
                row.append(".")
        lines.append(" ".join(row))
    return "\n".join(lines)


def render_rgb(
    state: EnvState, params: EnvParams, cell: int = 24, show_regions: bool = False
) -> np.ndarray:
    """An ``(H * cell, W * cell, 3)`` uint8 image of the state."""
    walls = np.asarray(params.walls)
    items = np.asarray(state.items)
    regions = np.asarray(params.region_map)
    height, width = walls.shape
    image = np.empty((height * cell, width * cell, 3), np.uint8)
    yy, xx = np.mgrid[0:cell, 0:cell]
    centre = (cell - 1) / 2
    disc = (yy - centre) ** 2 + (xx - centre) ** 2 <= (cell * 0.35) ** 2
    square = (np.abs(yy - centre) <= cell * 0.3) & (np.abs(xx - centre) <= cell * 0.3)
    agent = tuple(int(v) for v in np.asarray(state.agent_pos))
    for r in range(height):
        for c in range(width):
            tile = image[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
            base = FREE_COLOUR
            if show_regions:
                base = REGION_TINTS[regions[r, c] % len(REGION_TINTS)].astype(np.uint8)
            tile[:] = WALL_COLOUR if walls[r, c] else base
            tile[0, :] = tile[:, 0] = 200  # grid lines
            if items[r, c] > 0:
                tile[square] = OBJECTIVE_COLOURS[(items[r, c] - 1) % len(OBJECTIVE_COLOURS)]
            if (r, c) == agent:
                tile[disc] = AGENT_COLOUR
    return image
