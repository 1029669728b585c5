"""GPB PPO: configuration, losses and the trainer."""

from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.train import PPO, RunnerState, make_train

__all__ = ["PPO", "PPOConfig", "RunnerState", "make_train"]
