"""Multi-objective item gathering (docs/spec.md §1)."""

from gpbppo.envs.gathering.env import ACTION_NAMES, NUM_ACTIONS, GatheringEnv
from gpbppo.envs.gathering.layouts import PRESETS, GatheringSpec, parse_layout, parse_walls
from gpbppo.envs.gathering.types import EnvParams, EnvState

__all__ = [
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "EnvParams",
    "EnvState",
    "GatheringEnv",
    "GatheringSpec",
    "PRESETS",
    "parse_layout",
    "parse_walls",
]
