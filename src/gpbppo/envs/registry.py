"""``make(id) -> (env, params)`` over the registered gathering variants.

Ids are versioned (``gather-2obj-v0``); the bare preset name (``gather-2obj``) is an alias of
its latest version. ``make_from_spec`` builds any variant from data, so new layouts need no code.
"""

from __future__ import annotations

import difflib
from dataclasses import replace

import jax.numpy as jnp
import numpy as np

from gpbppo.envs.gathering.env import GatheringEnv
from gpbppo.envs.gathering.layouts import PRESETS, GatheringSpec, parse_regions, parse_walls
from gpbppo.envs.gathering.types import EnvParams

VERSION = "v0"


def registered_ids() -> list[str]:
    """All versioned environment ids."""
    return [f"{name}-{VERSION}" for name in PRESETS]


def canonical_id(env_id: str) -> str:
    """The versioned id for ``env_id`` (alias or versioned); ``ValueError`` if unknown."""
    name = env_id[: -len(VERSION) - 1] if env_id.endswith(f"-{VERSION}") else env_id
    if name not in PRESETS:
        close = difflib.get_close_matches(env_id, list(PRESETS) + registered_ids(), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(
            f"unknown environment id {env_id!r}{hint} (known: {', '.join(registered_ids())})"
        )
    return f"{name}-{VERSION}"


def spec_of(env_id: str) -> GatheringSpec:
    """The data that defines a registered environment."""
    return PRESETS[canonical_id(env_id)[: -len(VERSION) - 1]]


def make_from_spec(spec: GatheringSpec) -> tuple[GatheringEnv, EnvParams]:
    """Build ``(env, params)`` from a ``GatheringSpec``, validating it."""
    for name in ("height", "width", "num_objectives", "items_per_objective", "max_steps"):
        value = getattr(spec, name)
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if spec.num_objectives > 9:
        raise ValueError(f"num_objectives must be at most 9, got {spec.num_objectives}")
    shape = (spec.height, spec.width)
    walls = parse_walls(spec.walls) if spec.walls else np.zeros(shape, bool)
    if walls.shape != shape:
        raise ValueError(f"walls layout has shape {walls.shape}, expected {shape}")
    free = int((~walls).sum())
    needed = 1 + spec.num_objectives * spec.items_per_objective
    if free < needed:
        raise ValueError(
            f"grid has {free} free cells but needs {needed} (1 agent + "
            f"{spec.num_objectives} x {spec.items_per_objective} items)"
        )
    regions = parse_regions(spec.region_map) if spec.region_map else np.zeros(shape, np.int32)
    if regions.shape != shape:
        raise ValueError(f"region map has shape {regions.shape}, expected {shape}")
    num_regions = int(regions.max()) + 1
    missing = sorted(set(range(num_regions)) - set(np.unique(regions).tolist()))
    if missing:
        raise ValueError(
            f"region map uses regions up to {num_regions - 1} but never region(s) {missing}: "
            "number the regions 0..R-1"
        )
    prefs = np.asarray(spec.region_preferences, np.float32)
    if spec.region_map:
        if prefs.shape != (num_regions, spec.num_objectives):
            raise ValueError(
                f"region_preferences has shape {prefs.shape}, expected "
                f"({num_regions}, {spec.num_objectives}): one preference per region"
            )
        bad = ~np.isfinite(prefs).all(1) | (prefs < 0).any(1) | (np.abs(prefs.sum(1) - 1) > 1e-6)
        if bad.any():
            r = int(np.argmax(bad))
            raise ValueError(
                f"region {r} preference {prefs[r].tolist()} is not on the simplex "
                "(entries >= 0 summing to 1)"
            )
    else:
        prefs = np.full((1, spec.num_objectives), 1.0 / spec.num_objectives, np.float32)
    env = GatheringEnv(spec.height, spec.width, spec.num_objectives, spec.items_per_objective)
    params = EnvParams(
        walls=jnp.asarray(walls),
        max_steps=jnp.asarray(spec.max_steps, jnp.int32),
        region_map=jnp.asarray(regions),
        region_preferences=jnp.asarray(prefs),
    )
    return env, params


def make(env_id: str, **overrides) -> tuple[GatheringEnv, EnvParams]:
    """``(env, params)`` of a registered id; keyword ``overrides`` replace spec fields."""
    spec = spec_of(env_id)
    if overrides:
        spec = replace(spec, **overrides)
    return make_from_spec(spec)
