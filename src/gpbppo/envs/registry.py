"""``make(id) -> (env, params)`` over the registered JAX environments.

The gathering variants' ids are versioned (``gather-2obj-v0``); the bare preset name
(``gather-2obj``) is an alias of its latest version. ``make_from_spec`` builds any variant from
data, so new layouts need no code. The JAX ports of MO-Gymnasium environments keep
MO-Gymnasium's ids (``deep-sea-treasure-v0``, ``resource-gathering-v0``).

``make_env(id, rollout)`` is what the trainer and the policy use: a JAX environment where there
is one (rollout ``"auto"`` or ``"jax"``), else any MO-Gymnasium id as a ``HostEnvSpec`` (rollout
``"host"``, stepped on the host, ``params`` None).
"""

from __future__ import annotations

import difflib
from dataclasses import replace

import jax.numpy as jnp
import numpy as np

from gpbppo.envs.deep_sea_treasure import DeepSeaTreasure
from gpbppo.envs.gathering.env import GatheringEnv
from gpbppo.envs.gathering.layouts import PRESETS, GatheringSpec, parse_regions, parse_walls
from gpbppo.envs.gathering.types import EnvParams
from gpbppo.envs.resource_gathering import ResourceGathering

VERSION = "v0"
# JAX ports of MO-Gymnasium environments, under MO-Gymnasium's ids
PORTS = {"deep-sea-treasure-v0": DeepSeaTreasure, "resource-gathering-v0": ResourceGathering}
ROLLOUTS = ("auto", "jax", "host")


def registered_ids() -> list[str]:
    """All versioned ids of the gathering variants (the environments of SPEC §1)."""
    return [f"{name}-{VERSION}" for name in PRESETS]


def is_gathering(env_id: str) -> bool:
    """Whether ``env_id`` names a gathering variant (alias or versioned)."""
    name = env_id[: -len(VERSION) - 1] if env_id.endswith(f"-{VERSION}") else env_id
    return name in PRESETS


def canonical_id(env_id: str) -> str:
    """The versioned id for ``env_id`` (alias or versioned); ``ValueError`` if unknown."""
    if env_id in PORTS:
        return env_id
    name = env_id[: -len(VERSION) - 1] if env_id.endswith(f"-{VERSION}") else env_id
    if name not in PRESETS:
        known = registered_ids() + list(PORTS)
        close = difflib.get_close_matches(env_id, list(PRESETS) + known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown environment id {env_id!r}{hint} (known: {', '.join(known)})")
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


def make(env_id: str, **overrides):
    """``(env, params)`` of a registered JAX environment; for a gathering variant, keyword
    ``overrides`` replace spec fields."""
    if env_id in PORTS:
        if overrides:
            raise ValueError(f"{env_id} takes no overrides, got {', '.join(overrides)}")
        env = PORTS[env_id]()
        return env, env.default_params()
    spec = spec_of(env_id)
    if overrides:
        spec = replace(spec, **overrides)
    return make_from_spec(spec)


def make_env(env_id: str, rollout: str = "auto"):
    """``(env, params)`` for training or inference: a JAX environment (``rollout`` "auto" or
    "jax") or a MO-Gymnasium one stepped on the host (``rollout`` "host", or "auto" for an id
    with no JAX version): ``(HostEnvSpec, None)``."""
    if rollout not in ROLLOUTS:
        raise ValueError(f"rollout must be one of {', '.join(ROLLOUTS)}, got {rollout!r}")
    if is_gathering(env_id) and rollout == "host":
        raise ValueError(
            f"{env_id} runs in JAX only; use gpbppo/{env_id} through gymnasium for the host"
        )
    if rollout != "host" and (env_id in PORTS or is_gathering(env_id)):
        return make(env_id)
    if rollout == "jax":
        raise ValueError(
            f"{env_id} has no JAX version (JAX environments: "
            f"{', '.join(registered_ids() + list(PORTS))}); use rollout 'host' or 'auto'"
        )
    try:
        from gpbppo.envs.mo_gym import host_spec
    except ImportError:
        raise ValueError(
            f"{env_id!r} is not a JAX environment ({', '.join(registered_ids() + list(PORTS))})"
            " and MO-Gymnasium is not installed: pip install 'gpbppo[gym]' for its ids"
        ) from None
    try:
        return host_spec(env_id), None
    except ValueError as err:
        if "unknown environment id" in str(err):
            raise ValueError(
                f"{err} (JAX environments: {', '.join(registered_ids() + list(PORTS))}; "
                "or any MO-Gymnasium id)"
            ) from None
        raise
