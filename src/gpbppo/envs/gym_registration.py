"""The ``gpbppo/<name>-v0`` Gymnasium ids, registered without importing JAX.

``import gpbppo`` calls ``register_gymnasium_envs`` when Gymnasium is installed, so it has to
stay cheap: the ids point at the environment class by a string entry point
(``"gpbppo.envs.gym_env:GatheringGymEnv"``), which Gymnasium imports only in ``make``, and
this module imports only Gymnasium's registry and the presets' data (``gathering.layouts``,
NumPy), not ``gpbppo.envs.registry`` (JAX, about 1.5 s). ``PRESET_NAMES`` and ``VERSION``
are the layouts' (``tests/test_startup.py`` checks them against the registry's).

Gymnasium 1.x has no plugin entry points: a package registers its ids when imported. So after
``import gpbppo`` (``gymnasium.register_envs(gpbppo)`` says so to linters, as Gymnasium
documents for its plugins), or in the ``module:id`` form that imports it,
``gymnasium.make("gpbppo:gpbppo/gather-2obj-v0")``, the ids work; the latter also in spawned
vector-env workers, which start without ``gpbppo`` imported. Each id carries
``max_episode_steps`` (the horizon ``T``): the ``TimeLimit`` Gymnasium adds then ends the
episode on the step the environment itself truncates (or, with ``observe_time``, terminates).
"""

from __future__ import annotations

from gpbppo.envs.gathering.layouts import PRESETS, VERSION

NAMESPACE = "gpbppo"
PRESET_NAMES = tuple(PRESETS)
ENTRY_POINT = "gpbppo.envs.gym_env:GatheringGymEnv"


def gymnasium_id(name: str) -> str:
    """``"gather-2obj"`` -> ``"gpbppo/gather-2obj-v0"``."""
    return f"{NAMESPACE}/{name}-{VERSION}"


def register_gymnasium_envs() -> list[str]:
    """Register every gathering preset with Gymnasium (idempotent); returns the ids.

    Raises ``ImportError`` when Gymnasium is not installed.
    """
    from gymnasium.envs.registration import register, registry

    ids = []
    for name in PRESET_NAMES:
        env_id = gymnasium_id(name)
        if env_id not in registry:
            register(
                id=env_id,
                entry_point=ENTRY_POINT,
                kwargs={"env_id": name},
                max_episode_steps=PRESETS[name].max_steps,
            )
        ids.append(env_id)
    return ids


def register_gymnasium_variant(name: str, variant: dict, max_steps: int) -> str:
    """Register ``gpbppo/<name>`` (no version: a variant's name is its id) for a variant given
    by its whole definition (``Variant.to_dict``), so that the id's kwargs rebuild it in any
    process; re-registering replaces it. Raises ``ImportError`` without Gymnasium."""
    from gymnasium.envs.registration import register, registry

    env_id = f"{NAMESPACE}/{name}"
    registry.pop(env_id, None)  # a variant re-registered with overwrite=True
    register(
        id=env_id, entry_point=ENTRY_POINT, kwargs={"env_id": variant}, max_episode_steps=max_steps
    )
    return env_id
