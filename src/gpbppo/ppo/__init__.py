"""GPB PPO: configuration, losses and the trainers (``make_trainer`` picks one per config)."""

from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.factory import make_trainer
from gpbppo.ppo.state import RunnerState
from gpbppo.ppo.train import PPO, make_train

__all__ = ["PPO", "PPOConfig", "RunnerState", "make_train", "make_trainer"]
