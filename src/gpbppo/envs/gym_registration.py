"""The ``gpbppo/<name>-v0`` Gymnasium ids, registered without importing JAX.

``import gpbppo`` calls ``register_gymnasium_envs`` when Gymnasium is installed, so it has to
stay cheap: the ids point at the environment class by a string entry point
(``"gpbppo.envs.gym_env:GatheringGymEnv"``), which Gymnasium imports only in ``make``. This
module therefore imports nothing but Gymnasium's registry (Gymnasium itself: numpy, about
0.1 s), not ``gpbppo.envs.registry`` (JAX, about 1.5 s); the preset names and version are
repeated here, and ``tests/test_startup.py`` checks that they match the registry's.
Gymnasium 1.x has no plugin entry points, so registering at import is the way to make
``gymnasium.make("gpbppo/gather-2obj-v0")`` work after ``import gpbppo``.
"""

from __future__ import annotations

NAMESPACE = "gpbppo"
VERSION = "v0"  # gpbppo.envs.registry.VERSION
PRESET_NAMES = ("gather-2obj", "gather-3obj")  # the keys of gpbppo.envs.gathering.PRESETS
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
            register(id=env_id, entry_point=ENTRY_POINT, kwargs={"env_id": name})
        ids.append(env_id)
    return ids
