"""gpbppo: Generalized Preference-Based PPO for multi-objective reinforcement learning."""

from gpbppo.alignment.align import Expert, align, load_experts, make_expert
from gpbppo.alignment.demos import (
    Demonstrations,
    load_demonstrations,
    record_demonstrations,
    save_demonstrations,
)
from gpbppo.alignment.infer import PreferenceEstimate, infer_preference
from gpbppo.envs.registry import make, registered_ids
from gpbppo.policy import Policy, load_policy

__version__ = "0.1.0"

try:  # Gymnasium is optional: with it, gpbppo/<id> ids are registered for gymnasium.make
    from gpbppo.envs.gym_env import register_gymnasium_envs
except ImportError:
    pass
else:
    register_gymnasium_envs()
__all__ = [
    "Demonstrations",
    "Expert",
    "Policy",
    "PreferenceEstimate",
    "__version__",
    "align",
    "infer_preference",
    "load_demonstrations",
    "load_experts",
    "load_policy",
    "make",
    "make_expert",
    "record_demonstrations",
    "registered_ids",
    "save_demonstrations",
]
