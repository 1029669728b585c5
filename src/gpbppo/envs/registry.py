"""``make(id) -> (env, params)`` over the registered JAX environments.

The gathering variants' ids are versioned (``gather-2obj-v0``); the bare preset name
(``gather-2obj``) is an alias of its latest version. ``make_from_spec`` builds any variant from
data, so new layouts need no code: ``make`` also takes a ``GatheringSpec``, a variant file
(``.toml``/``.json``, docs/variants.md) or a dict of its fields, and ``register(name, spec)``
names a variant in this process so that every id-taking function (``env_kind``,
``canonical_id``, ``spec_of``, ``load_env``) takes the name. The JAX ports of MO-Gymnasium
environments keep MO-Gymnasium's ids (``deep-sea-treasure-v0``, ``resource-gathering-v0``).

``resolve_env_id`` turns whatever names an environment into the string a config holds
(registering a variant under its name) and ``portable_env_id`` back into what a run file
holds: the id itself, or a variant's whole definition (``Variant.to_dict``), so a run of a
variant reloads in a process that never saw its file.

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

from gpbppo.choices import check_choice
from gpbppo.envs.deep_sea_treasure import DeepSeaTreasure
from gpbppo.envs.gathering.env import GatheringEnv
from gpbppo.envs.gathering.layouts import PRESETS, REGION_PREFERENCES, VERSION, GatheringSpec
from gpbppo.envs.gathering.types import EnvParams
from gpbppo.envs.gathering.variants import (
    Variant,
    is_variant_file,
    preset_name,
    register_variant,
    registered_variant,
    resolve_variant,
    validate_spec,
    variant_names,
)
from gpbppo.envs.kinds import HOST, JAX, EnvKind, UnknownEnvironment
from gpbppo.envs.resource_gathering import ResourceGathering

# JAX ports of MO-Gymnasium environments, under MO-Gymnasium's ids
PORTS = {"deep-sea-treasure-v0": DeepSeaTreasure, "resource-gathering-v0": ResourceGathering}
ROLLOUTS = ("auto", "jax", "host")


def registered_ids() -> list[str]:
    """All versioned ids of the gathering variants (the environments of docs/spec.md §1)."""
    return [f"{name}-{VERSION}" for name in PRESETS]


def _jax_ids() -> str:
    return ", ".join(registered_ids() + variant_names() + list(PORTS))


def _is_gathering(env_id: str) -> bool:
    """A preset (id or alias) or a variant registered in this process."""
    return preset_name(env_id) is not None or registered_variant(env_id) is not None


def env_kind(env_id: str, rollout: str = "auto") -> EnvKind:
    """What ``env_id`` is when rolled out by ``rollout`` ("auto", "jax" or "host"), without
    building it: JAX where the id has a JAX version (unless "host"), else host. ``ValueError``
    for a rollout the id cannot have. An id that is neither a JAX environment nor a
    MO-Gymnasium one is only found out by ``load_env``."""
    check_choice(rollout, ROLLOUTS, "rollout")
    gathering = _is_gathering(env_id)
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
    """The versioned id for ``env_id`` (alias or versioned; a registered variant's name is its
    own id); ``ValueError`` if unknown."""
    if env_id in PORTS or registered_variant(env_id) is not None:
        return env_id
    name = preset_name(env_id)
    if name is None:
        known = registered_ids() + variant_names() + list(PORTS)
        close = difflib.get_close_matches(env_id, list(PRESETS) + known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownEnvironment(
            f"unknown environment id {env_id!r}{hint} (known: {', '.join(known)})"
        )
    return f"{name}-{VERSION}"


def spec_of(env_id: str) -> GatheringSpec:
    """The data that defines a gathering environment (a preset or a registered variant)."""
    canonical = canonical_id(env_id)
    variant = registered_variant(canonical)
    return variant.spec if variant is not None else PRESETS[preset_name(canonical)]


def region_preferences_of(env_id: str) -> tuple[tuple[float, ...], ...]:
    """What each region of a gathering environment favours, ``(R, K)`` rows: the presets'
    (``REGION_PREFERENCES``), a variant's from its file; a variant without them has them only
    if it has one region (the uniform preference, docs/spec.md §1.5). ``ValueError`` else."""
    canonical = canonical_id(env_id)
    variant = registered_variant(canonical)
    if variant is None:
        name = preset_name(canonical)
        if name is None:
            raise ValueError(
                f"{env_id} is not a gathering environment: it has no preset region "
                "preferences; pass region_preferences (R, K)"
            )
        return REGION_PREFERENCES[name]
    if variant.region_preferences is not None:
        return variant.region_preferences
    _, regions = validate_spec(variant.spec, f"variant {variant.name!r}")
    if regions.max() > 0:
        raise ValueError(
            f"variant {variant.name!r} has {int(regions.max()) + 1} regions but no "
            "region_preferences: add them to its file (one row per region, docs/variants.md)"
            " or pass region_preferences (R, K) to the region shift"
        )
    k = variant.spec.num_objectives
    return (tuple(1.0 / k for _ in range(k)),)


def register(
    name: str,
    spec: GatheringSpec | Variant | str | dict,
    region_preferences=None,
    overwrite: bool = False,
) -> str:
    """Name a gathering variant in this process, so that ``make(name)``, ``PPOConfig(env_id=
    name)`` and the commands run in it take the name; returns it. ``spec``: a
    ``GatheringSpec`` (with ``region_preferences (R, K)`` for the region shift, optional), a
    ``Variant``, a variant file or a dict of its fields. ``ValueError`` when the name is a
    preset's or versioned (``-v0``), or another definition holds it (unless ``overwrite``).
    With Gymnasium installed the variant is also ``gymnasium.make("gpbppo/<name>")``."""
    variant = resolve_variant(spec)
    if region_preferences is not None:
        variant = Variant.from_dict(
            {**variant.to_dict(), "region_preferences": region_preferences}, f"variant {name!r}"
        )
    variant = register_variant(Variant(name, variant.spec, variant.region_preferences), overwrite)
    _register_with_gymnasium(variant)
    return name


def _register_with_gymnasium(variant: Variant) -> None:
    try:
        from gpbppo.envs.gym_registration import register_gymnasium_variant
    except ImportError:  # Gymnasium is optional
        return
    register_gymnasium_variant(variant.name, variant.to_dict(), variant.spec.max_steps)


def resolve_env_id(env) -> str:
    """The string a config holds for ``env``: an id as given (a preset, a port, a registered
    variant or a MO-Gymnasium id), or for a variant (a ``GatheringSpec``, ``Variant``, file or
    dict of fields) its name, after registering it. A spec without a name is named after its
    content (``variant-<hash>``); a file after its ``name`` field, else its stem."""
    if isinstance(env, str) and not is_variant_file(env):
        return env
    variant = resolve_variant(env)
    return register(variant.name, variant)


def portable_env_id(env_id: str) -> str | dict:
    """What a run file stores for ``env_id``: the id, or for a registered variant its whole
    definition (``Variant.to_dict``), which ``resolve_env_id`` reads back in any process."""
    variant = registered_variant(env_id)
    return env_id if variant is None else variant.to_dict()


def make_from_spec(spec: GatheringSpec) -> tuple[GatheringEnv, EnvParams]:
    """Build ``(env, params)`` from a ``GatheringSpec``, validating it (``validate_spec``)."""
    walls, regions = validate_spec(spec, "GatheringSpec")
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


def make(env_id, **overrides):
    """``(env, params)`` of a JAX environment: a registered id, or a gathering variant given as
    a ``GatheringSpec``, a ``Variant``, a variant file or a dict of its fields. For a gathering
    variant, keyword ``overrides`` replace spec fields."""
    if isinstance(env_id, str) and env_id in PORTS:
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
    spec = spec_of(env_id) if isinstance(env_id, str) and not is_variant_file(env_id) else None
    if spec is None:
        spec = resolve_variant(env_id).spec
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


def missing_mo_gymnasium(env_id: str) -> ValueError:
    """The one-line error for a host environment id without MO-Gymnasium installed (the CLI
    prints it as a bad input, not a bug)."""
    return ValueError(
        f"{env_id!r} is not a JAX environment ({_jax_ids()}) and MO-Gymnasium is not "
        "installed: pip install 'gpbppo[gym]' for its ids"
    )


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
        raise missing_mo_gymnasium(env_id) from None
    try:
        return LoadedEnv(kind, host_spec(env_id), None)
    except ImportError as err:  # MO-Gymnasium, or the env's own dependency (MuJoCo...)
        raise ValueError(f"{env_id}: {err}") from None
    except UnknownEnvironment as err:
        raise UnknownEnvironment(
            f"{err} (JAX environments: {_jax_ids()}; or any MO-Gymnasium id)"
        ) from None


def make_env(env_id: str, rollout: str = "auto") -> tuple[Any, Any]:
    """``(env, params)`` of ``load_env(env_id, rollout)``, for callers that only need the
    environment (its shapes and number of objectives)."""
    loaded = load_env(env_id, rollout)
    return loaded.env, loaded.params
