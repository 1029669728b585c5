"""``make_trainer(config)``: the trainer a config's environment needs, chosen by its kind.

A JAX environment (``EnvKind.is_jax``) trains with ``PPO``, whose rollout is compiled with the
update; a MO-Gymnasium one stepped on the host with ``HostPPO``. This module sits above both,
so neither trainer knows of the other.
"""

from __future__ import annotations

from gpbppo.envs.registry import env_kind, missing_mo_gymnasium
from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.train import PPO


def make_trainer(config: PPOConfig) -> PPO:
    """The trainer of ``config`` (``PPO`` or ``HostPPO``), its environment built once and the
    config validated against it."""
    if env_kind(config.env_id, config.rollout).is_host:
        # imported here: the host path needs MO-Gymnasium, an optional extra
        try:
            from gpbppo.ppo.host import HostPPO
        except ImportError:
            raise missing_mo_gymnasium(config.env_id) from None

        return HostPPO.create(config)
    return PPO.create(config)
