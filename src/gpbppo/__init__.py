"""gpbppo: Generalized Preference-Based PPO for multi-objective reinforcement learning."""

from gpbppo.envs.registry import make, registered_ids

__version__ = "0.1.0"
__all__ = ["__version__", "make", "registered_ids"]
