"""Multi-objective item gathering (docs/spec.md §1).

The names below are loaded on first use (PEP 562): the JAX dynamics (``env``, ``types``) only
when asked for, so that the data modules (``layouts``, ``variants``), the NumPy twin
(``numpy_env``) and the Gymnasium face built on them import without JAX.
"""

from __future__ import annotations

import importlib

# public name -> the module that defines it
_EXPORTS = {
    "ACTION_NAMES": "gpbppo.envs.gathering.env",
    "NUM_ACTIONS": "gpbppo.envs.gathering.env",
    "GatheringEnv": "gpbppo.envs.gathering.env",
    "EnvParams": "gpbppo.envs.gathering.types",
    "EnvState": "gpbppo.envs.gathering.types",
    "PRESETS": "gpbppo.envs.gathering.layouts",
    "GatheringSpec": "gpbppo.envs.gathering.layouts",
    "parse_layout": "gpbppo.envs.gathering.layouts",
    "parse_walls": "gpbppo.envs.gathering.layouts",
    "Variant": "gpbppo.envs.gathering.variants",
    "load_variant": "gpbppo.envs.gathering.variants",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'gpbppo.envs.gathering' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value  # later lookups find it without calling __getattr__
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
