"""``make(id) -> (env, params)`` over the registered JAX environments.

The gathering variants' ids are versioned (``gather-2obj-v0``); the bare preset name
(``gather-2obj``) is an alias of its latest version. ``make_from_spec`` builds any variant from
data, so new layouts need no code. The JAX ports of MO-Gymnasium environments keep
MO-Gymnasium's ids (``deep-sea-treasure-v0``, ``resource-gathering-v0``).

``env_kind(id, rollout)`` says what an id is (``kinds.EnvKind``: stepped in JAX or on the host,
a gathering grid or not) without building anything; ``load_env(id, rollout)`` is what the
trainer and the policy build: the kind with the environment, a JAX one where there is one
(rollout ``"auto"`` or ``"jax"``), else any MO-Gymnasium id as a ``HostEnvSpec`` (rollout
``"host"``, stepped on the host).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, replace
from typing import Any

import jax.numpy as jnp
import numpy as np

from gpbppo.envs.deep_sea_treasure import DeepSeaTreasure
from gpbppo.envs.gathering.env import GatheringEnv
from gpbppo.envs.gathering.layouts import PRESETS, GatheringSpec, parse_regions, parse_walls
from gpbppo.envs.gathering.types import EnvParams
from gpbppo.envs.kinds import HOST, JAX, EnvKind, UnknownEnvironment
from gpbppo.envs.resource_gathering import ResourceGathering

VERSION = "v0"
# JAX ports of MO-Gymnasium environments, under MO-Gymnasium's ids
PORTS = {"deep-sea-treasure-v0": DeepSeaTreasure, "resource-gathering-v0": ResourceGathering}
ROLLOUTS = ("auto", "jax", "host")


def registered_ids() -> list[str]:
    """All versioned ids of the gathering variants (the environments of docs/spec.md §1)."""
    return [f"{name}-{VERSION}" for name in PRESETS]


def _preset_name(env_id: str) -> str:
    """``"gather-2obj-v0"`` or ``"gather-2obj"`` -> ``"gather-2obj"`` (a key of ``PRESETS``
    when ``env_id`` names a gathering variant)."""
    return env_id[: -len(VERSION) - 1] if env_id.endswith(f"-{VERSION}") else env_id


def _jax_ids() -> str:
    return ", ".join(registered_ids() + list(PORTS))


def env_kind(env_id: str, rollout: str = "auto") -> EnvKind:
    """What ``env_id`` is when rolled out by ``rollout`` ("auto", "jax" or "host"), without
    building it: JAX where the id has a JAX version (unless "host"), else host. ``ValueError``
    for a rollout the id cannot have. An id that is neither a JAX environment nor a
    MO-Gymnasium one is only found out by ``load_env``."""
    if rollout not in ROLLOUTS:
        raise ValueError(f"rollout must be one of {', '.join(ROLLOUTS)}, got {rollout!r}")
    gathering = _preset_name(env_id) in PRESETS
    if gathering and rollout == HOST:
        raise ValueError(
            f"{env_id} runs in JAX only; use gpbppo/{env_id} through gymnasium for the host"
        )
    has_jax = gathering or env_id in PORTS
    if rollout == JAX and not has_jax:
        raise ValueError(
            f"{env_id} has no JAX version (JAX environments: {_jax_ids()}); use rollout "
            "'host' or 'auto'"
        )
    return EnvKind(env_id, JAX if has_jax and rollout != HOST else HOST, gathering)


def is_gathering(env_id: str) -> bool:
    """Whether ``env_id`` names a gathering variant (alias or versioned): ``env_kind``'s."""
    return env_kind(env_id).gathering


def canonical_id(env_id: str) -> str:
    """The versioned id for ``env_id`` (alias or versioned); ``ValueError`` if unknown."""
    if env_id in PORTS:
        return env_id
    name = _preset_name(env_id)
    if name not in PRESETS:
        known = registered_ids() + list(PORTS)
        close = difflib.get_close_matches(env_id, list(PRESETS) + known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownEnvironment(
            f"unknown environment id {env_id!r}{hint} (known: {', '.join(known)})"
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
    env = GatheringEnv(
        spec.height,
        spec.width,
        spec.num_objectives,
        spec.items_per_objective,
        time_horizon=spec.max_steps if spec.observe_time else None,
    )
    params = EnvParams(
        walls=jnp.asarray(walls),
        max_steps=jnp.asarray(spec.max_steps, jnp.int32),
        region_map=jnp.asarray(regions),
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
    if "region_preferences" in overrides:
        raise ValueError(
            "region_preferences are scenario data, not environment parameters: pass them to "
            "the region shift (gpbppo.evaluation.scenarios.region_shift_episodes(..., "
            "region_preferences)); the presets' are scenarios.region_preferences(env_id)"
        )
    spec = spec_of(env_id)
    if overrides:
        spec = replace(spec, **overrides)
    return make_from_spec(spec)


@dataclass(frozen=True)
class LoadedEnv:
    """An environment built for training or inference, with its kind.

    ``env``: the JAX environment (``kind.is_jax``; ``params`` its ``EnvParams``-like params)
    or, for a host environment, the ``mo_gym.HostEnvSpec`` its vector envs are made from
    (``params`` None: the host environments keep their own configuration).
    """

    kind: EnvKind
    env: Any
    params: Any

    @property
    def num_objectives(self) -> int:
        return self.env.num_objectives


def load_env(env_id: str, rollout: str = "auto", observe_time: bool = False) -> LoadedEnv:
    """Build ``env_id`` for ``rollout`` (see ``env_kind``): ``make`` for a JAX environment,
    ``mo_gym.host_spec`` for a MO-Gymnasium one; ``observe_time`` (gathering variants only) adds
    the time-to-go plane and makes the horizon terminal (``GatheringSpec.observe_time``).
    ``ValueError`` (``UnknownEnvironment`` for an unknown id) naming what does not fit."""
    kind = env_kind(env_id, rollout)
    if observe_time and not kind.gathering:
        raise ValueError(
            f"observe_time adds a plane to the gathering grids' observation; {env_id} is not "
            "a gathering variant"
        )
    if kind.is_jax:
        env, params = make(env_id, **({"observe_time": True} if observe_time else {}))
        return LoadedEnv(kind, env, params)
    try:
        from gpbppo.envs.mo_gym import host_spec
    except ImportError:
        raise ValueError(
            f"{env_id!r} is not a JAX environment ({_jax_ids()}) and MO-Gymnasium is not "
            "installed: pip install 'gpbppo[gym]' for its ids"
        ) from None
    try:
        return LoadedEnv(kind, host_spec(env_id), None)
    except UnknownEnvironment as err:
        raise UnknownEnvironment(
            f"{err} (JAX environments: {_jax_ids()}; or any MO-Gymnasium id)"
        ) from None


def make_env(env_id: str, rollout: str = "auto") -> tuple[Any, Any]:
    """``(env, params)`` of ``load_env(env_id, rollout)``, for callers that only need the
    environment (its shapes and number of objectives)."""
    loaded = load_env(env_id, rollout)
    return loaded.env, loaded.params
