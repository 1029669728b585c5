"""gpbppo: Generalized Preference-Based PPO for multi-objective reinforcement learning.

The public names below are loaded on first use (PEP 562), so ``import gpbppo`` (and
``import gpbppo.envs``) stays light: the environments without flax, optax or the trainer.
Importing the package registers the gathering presets with Gymnasium when it is installed
(``gymnasium.make("gpbppo/gather-2obj-v0")``; ``gymnasium.register_envs(gpbppo)`` names the
import for linters, and ``gymnasium.make("gpbppo:gpbppo/gather-2obj-v0")`` imports it) and
imports no JAX, so ``gpbppo --help`` answers at once.
"""

from __future__ import annotations

import importlib

from gpbppo._version import __version__

# public name -> the module that defines it
_EXPORTS = {
    "Demonstrations": "gpbppo.alignment.demos",
    "Expert": "gpbppo.alignment.align",
    "GatheringSpec": "gpbppo.envs.gathering.layouts",
    "Policy": "gpbppo.policy",
    "PreferenceEstimate": "gpbppo.alignment.infer",
    "align": "gpbppo.alignment.align",
    "infer_preference": "gpbppo.alignment.infer",
    "load_demonstrations": "gpbppo.alignment.demos",
    "load_experts": "gpbppo.alignment.align",
    "load_policy": "gpbppo.policy",
    "make": "gpbppo.envs.registry",
    "make_expert": "gpbppo.alignment.align",
    "record_demonstrations": "gpbppo.alignment.demos",
    "register": "gpbppo.envs.registry",
    "registered_ids": "gpbppo.envs.registry",
    "save_demonstrations": "gpbppo.alignment.demos",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'gpbppo' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value  # later lookups find it without calling __getattr__
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


def _register_gymnasium_envs() -> None:
    """Gymnasium is optional: with it, the gpbppo/<id> ids are registered for gymnasium.make.

    By string entry points, from a module that imports no JAX: ``gpbppo --help`` pays for
    Gymnasium's import (about 0.1 s), not for JAX's."""
    import contextlib

    from gpbppo.envs.gym_registration import register_gymnasium_envs

    with contextlib.suppress(ImportError):  # raised when Gymnasium is not installed
        register_gymnasium_envs()


_register_gymnasium_envs()
del _register_gymnasium_envs
