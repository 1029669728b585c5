"""The grid's symmetries: a network averaged over them is equivariant by construction.

The gathering grids (docs/spec.md §1) place the agent and the items uniformly and have no walls,
so turning or mirroring a layout turns or mirrors its optimal plans: the optimal policy is
*equivariant* (``pi*(g a | g s) = pi*(a | s)``) under the square's eight symmetries (the dihedral
group: four rotations, four reflections) and its values are invariant. A network ``f`` is not,
and its mistakes on a layout and on the same layout turned differ. Averaging its outputs over
the group,

    logits(s)[a] = mean_g f(g s)[g a],        values(s) = mean_g v(g s),

gives a network that is equivariant whatever its parameters (the group averaging of, e.g.,
Cohen & Welling 2016's group-equivariant networks, here over the whole network rather than per
layer) with the same parameters as ``f``: one trained without it can be averaged afterwards.
It costs ``|G|`` forward passes (the copies ride in the batch).

An element ``g`` is a transpose of the grid's two axes, then a flip of the rows, then a flip of
the columns (``GridMap``); the group a name gives (``SYMMETRIES``):

- ``"none"``: the identity only (the thesis' network);
- ``"flips"``: the two mirrorings and their product, the half turn (any rectangle);
- ``"dihedral"``: those and the transposes, all eight (square grids).

Actions follow the cells: each action has a direction ``(drow, dcol)`` (``(0, 0)`` for one that
has none), and ``g`` sends the ``i``-th action of direction ``d`` to the ``i``-th action of
direction ``g d`` (``action_permutation``): on the gathering grids ``up`` goes where ``up`` is
sent and ``collect-up`` where ``collect-up`` is.

Shapes: a grid ``(..., H, W, C)``; directions ``A`` pairs; a permutation ``(A,)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from gpbppo.choices import check_choice

NONE, FLIPS, DIHEDRAL = "none", "flips", "dihedral"
SYMMETRIES = (NONE, FLIPS, DIHEDRAL)
AUTO = "auto"  # the largest of SYMMETRIES an environment keeps (``largest_symmetry``)


def check_symmetry(symmetry: str, name: str = "symmetry") -> str:
    """``symmetry`` if it is one of ``SYMMETRIES``, else ``ValueError`` naming them."""
    return check_choice(symmetry, SYMMETRIES, name)


@dataclass(frozen=True)
class GridMap:
    """One symmetry of a grid: transpose its axes (square grids), then flip its rows, then its
    columns. The identity is ``GridMap()``."""

    transpose: bool = False
    flip_rows: bool = False
    flip_cols: bool = False

    def grid(self, x: jnp.ndarray) -> jnp.ndarray:
        """The grid ``x (..., H, W, C)`` mapped: cell ``(r, c)`` goes to ``self.cell``'s."""
        if self.transpose:
            x = jnp.swapaxes(x, -3, -2)
        if self.flip_rows:
            x = jnp.flip(x, -3)
        if self.flip_cols:
            x = jnp.flip(x, -2)
        return x

    def direction(self, direction: Sequence[int]) -> tuple[int, int]:
        """Where the step ``(drow, dcol)`` goes: the direction of ``g``'s image of a move."""
        drow, dcol = (int(v) for v in direction)
        if self.transpose:
            drow, dcol = dcol, drow
        return (-drow if self.flip_rows else drow, -dcol if self.flip_cols else dcol)

    def cell(self, row: int, col: int, height: int, width: int) -> tuple[int, int]:
        """Where cell ``(row, col)`` of an ``H x W`` grid goes (the image grid is ``W x H``
        after a transpose)."""
        if self.transpose:
            row, col, height, width = col, row, width, height
        return (
            height - 1 - row if self.flip_rows else row,
            width - 1 - col if self.flip_cols else col,
        )


def group(symmetry: str, height: int, width: int) -> tuple[GridMap, ...]:
    """The elements of ``symmetry`` (``SYMMETRIES``) on an ``H x W`` grid, the identity first.
    ``"dihedral"`` needs a square grid (a transposed rectangle is another shape)."""
    check_symmetry(symmetry)
    if symmetry == NONE:
        return (GridMap(),)
    if symmetry == DIHEDRAL and height != width:
        raise ValueError(
            f"symmetry 'dihedral' turns the grid a quarter, which needs a square grid; this one "
            f"is {height} x {width} (use 'flips')"
        )
    transposes = (False, True) if symmetry == DIHEDRAL else (False,)
    return tuple(GridMap(t, r, c) for t in transposes for r in (False, True) for c in (False, True))


def action_permutation(element: GridMap, directions: Sequence[Sequence[int]]) -> np.ndarray:
    """``(A,)`` int32: ``p[a]`` is the action ``element`` sends action ``a`` to, given each
    action's direction ``directions (A, 2)``: the ``i``-th action of direction ``d`` goes to the
    ``i``-th of direction ``element.direction(d)``. ``ValueError`` if that action does not
    exist (the action set is not closed under the element)."""
    directions = [tuple(int(v) for v in d) for d in directions]
    by_direction: dict[tuple[int, int], list[int]] = {}
    for a, d in enumerate(directions):
        by_direction.setdefault(d, []).append(a)
    permutation = np.empty(len(directions), np.int32)
    for a, d in enumerate(directions):
        rank = by_direction[d].index(a)
        image = by_direction.get(element.direction(d), [])
        if rank >= len(image):
            raise ValueError(
                f"the actions are not closed under {element}: action {a} (direction {d}) has no "
                f"image of direction {element.direction(d)}"
            )
        permutation[a] = image[rank]
    return permutation


def invariant_layout(walls: np.ndarray, symmetry: str) -> bool:
    """Whether every element of ``symmetry`` maps the walls ``(H, W)`` bool onto themselves
    (then the dynamics are equivariant and averaging over the group is sound)."""
    walls = np.asarray(walls, bool)
    height, width = walls.shape
    if symmetry == DIHEDRAL and height != width:
        return False
    return all(
        np.array_equal(np.asarray(g.grid(jnp.asarray(walls)[..., None]))[..., 0], walls)
        for g in group(symmetry, height, width)
    )


def symmetry_refusal(symmetry: str, env, env_params=None) -> str | None:
    """Why ``symmetry`` cannot map ``env``'s states, or None where it can: it needs a grid
    observation ``(H, W, C)`` with ``env.action_directions``, a square one for "dihedral", and
    walls (``env_params.walls``, where given) that every element maps onto themselves."""
    if symmetry == NONE:
        return None
    shape = tuple(env.observation_shape)
    directions = getattr(env, "action_directions", None)
    if len(shape) == 1 or directions is None:
        return (
            f"maps a grid and its actions' directions (the gathering grids); this environment "
            f"observes {shape}" + ("" if len(shape) == 1 else " without action directions")
        )
    if symmetry == DIHEDRAL and shape[0] != shape[1]:
        return (
            f"turns the grid a quarter, which needs a square grid; this one is {shape[0]} x "
            f"{shape[1]} (use 'flips')"
        )
    walls = getattr(env_params, "walls", None)
    if walls is not None and not invariant_layout(walls, symmetry):
        return (
            "this layout's walls are not mapped onto themselves by every element, so its "
            "dynamics are not symmetric"
        )
    return None


def check_symmetric_env(symmetry: str, env, env_params=None, name: str = "symmetry") -> None:
    """``ValueError`` unless ``symmetry`` can map ``env``'s states (``symmetry_refusal``).
    ``name``: the option, for the message."""
    reason = symmetry_refusal(symmetry, env, env_params)
    if reason is not None:
        raise ValueError(f"{name}={symmetry!r} {reason}")


def largest_symmetry(env, env_params=None) -> str:
    """The largest group of ``SYMMETRIES`` that maps ``env``'s states: "dihedral" on an open
    square grid, "flips" on a rectangle or where the walls keep only the mirrorings, "none"
    elsewhere (vector observations, walls no mirroring keeps)."""
    for symmetry in (DIHEDRAL, FLIPS):
        if symmetry_refusal(symmetry, env, env_params) is None:
            return symmetry
    return NONE


def resolve_symmetry(symmetry: str, env, env_params=None, name: str = "symmetry") -> str:
    """The group ``symmetry`` names on ``env``: ``largest_symmetry`` for "auto", else
    ``symmetry`` itself once ``check_symmetric_env`` has passed it."""
    if symmetry == AUTO:
        return largest_symmetry(env, env_params)
    check_symmetric_env(symmetry, env, env_params, name)
    return symmetry


def map_samples(
    obs: jnp.ndarray,
    action: jnp.ndarray,
    index: jnp.ndarray,
    elements: Sequence[GridMap],
    permutations: np.ndarray,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Each sample mapped by an element of its own: ``obs (B, H, W, C)``, ``action (B,)``,
    ``index (B,)`` into ``elements`` (``G``; their ``permutations (G, A)``) -> ``obs'[b] =
    elements[index[b]].grid(obs[b])``, ``action'[b] = permutations[index[b], action[b]]`` (the
    same shapes: every element of a group keeps the grid's shape)."""
    mapped = jnp.stack([g.grid(obs) for g in elements])  # (G, B, H, W, C)
    obs = jnp.take_along_axis(mapped, index.reshape(1, -1, 1, 1, 1), axis=0)[0]
    return obs, jnp.asarray(permutations)[index, action]


def average_outputs(
    logits: jnp.ndarray, values: jnp.ndarray, permutations: np.ndarray
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Average a network's outputs over the group: ``logits (G, ..., A)`` and ``values (G, ...,
    K)`` of the ``G`` mapped grids, ``permutations (G, A)`` (``action_permutation`` of each
    element) -> ``(logits (..., A), values (..., K))`` with ``logits[a] = mean_g logits[g][p_g
    [a]]``."""
    permuted = jnp.stack([logits[i][..., p] for i, p in enumerate(np.asarray(permutations))])
    return permuted.mean(0), values.mean(0)


__all__ = [
    "DIHEDRAL",
    "FLIPS",
    "NONE",
    "SYMMETRIES",
    "GridMap",
    "action_permutation",
    "average_outputs",
    "check_symmetric_env",
    "check_symmetry",
    "group",
    "invariant_layout",
    "map_samples",
]
