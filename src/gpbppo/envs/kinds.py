"""What an environment id is, by capability: the vocabulary the registry answers in.

``EnvKind`` says how an environment is stepped (``"jax"``: a pure-JAX environment with
``reset(key, params)`` / ``step(key, state, action, params)``, compiled with the trainer;
``"host"``: a MO-Gymnasium environment stepped in Python) and whether it is one of the
gathering grids (docs/spec.md §1), which the thesis' protocols, play, demonstrations and the explorer
need (regions, rendering, a fixed horizon). Callers ask the kind instead of testing ids or
``params is None``.
"""

from __future__ import annotations

from dataclasses import dataclass

JAX = "jax"
HOST = "host"


class UnknownEnvironment(ValueError):
    """No registered environment has this id (the message names the closest known one)."""


@dataclass(frozen=True)
class EnvKind:
    """The capabilities of an environment id, known without building the environment.

    ``rollout`` is where it is stepped: ``"jax"`` or ``"host"`` (never ``"auto"``: that is
    resolved); ``gathering`` whether it is a gathering grid.
    """

    env_id: str
    rollout: str
    gathering: bool

    @property
    def is_jax(self) -> bool:
        """A JAX environment with params: rollouts, evaluation and scenarios compile."""
        return self.rollout == JAX

    @property
    def is_host(self) -> bool:
        """A MO-Gymnasium environment stepped on the host (no params, no compiled rollout)."""
        return self.rollout == HOST
