"""Decision-time rollout improvement: the policy, played greedily, as the base of a planner.

Before each action ``RolloutActor`` tries every action from the current state and follows it
with the base policy (the network's most likely action, at the same preference) to the
horizon, inside JAX; it takes the action whose simulated return ``sum_t w . r_t`` is highest,
the base policy's own action where that one is as good. This is the rollout algorithm of
approximate dynamic programming (Bertsekas, *Rollout, Policy Iteration, and Distributed
Reinforcement Learning*, 2020, ch. 2): on a deterministic environment the simulated returns are
the base policy's exact action values ``Q(s, a)`` of the undiscounted finite-horizon return
(the time is in the state), so this is one exact step of policy improvement, and every episode
it plays returns at least what the greedy policy returns from the same layout. The gap between
the two is what one more step of policy iteration would win: how far PPO stopped from being
greedy with respect to its own policy's values.

Cost: ``A`` simulated rollouts of ``T - 1`` steps before each of the ``T`` steps, about
``A T`` times the network passes of playing the policy (125 on ``gather-2obj``: 5 actions, 25
steps). The rollouts run all ``T - 1`` steps and count only the steps before the horizon (one
program for every step). Actions the network gives probability 0 (the no-op mask) are not
tried. Discrete actions only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gpbppo.evaluation.episodes import Actor, Constant, simulate
from gpbppo.preferences import scalarize
from gpbppo.struct import pytree_dataclass, static_field

# an action the network masks has logit -1e9 (``grid_inputs.mask_logits``): well below this
MASKED_LOGIT = -1e8
# returns that differ by less than this are a tie, kept for the base action (the grids'
# returns are sums of at most a few dozen weights: rounding differences are ~1e-6)
TIE = 1e-5


def _reward(env, env_params, step):
    """``simulate``'s record: each step's reward vector ``(K,)``."""
    return step.reward


@pytree_dataclass
class RolloutActor:
    """``base`` improved by one step of rollout (module docstring): an ``episodes`` actor.

    Attributes:
        base: the policy, played greedily (``Actor`` with ``greedy=True``).
        horizon: ``T``, the episode's length (static): each rollout counts the rewards up to it.
    """

    base: Actor
    horizon: int = static_field()

    def __call__(self, t, obs, preference, key, state=None, env=None, env_params=None):
        if state is None or env is None:
            raise ValueError("RolloutActor simulates: it needs the state and the environment")
        dist_params, _ = self.base.network.apply(self.base.params, obs[None], preference[None])
        logits = dist_params[0]  # (A,)
        base_action = jnp.argmax(logits)
        keys = jax.random.split(key, self.horizon - 1)
        # step i of a rollout from step t is step t + 1 + i of the episode
        before_horizon = jnp.arange(self.horizon - 1) < self.horizon - 1 - t

        def value(action):
            _, next_state, reward, _, _ = env.step(key, state, action, env_params)
            rewards = simulate(
                self.base, env, env_params, Constant(preference), next_state, keys, _reward
            )  # (T - 1, K)
            later = jnp.where(before_horizon, scalarize(rewards, preference), 0.0).sum()
            return scalarize(reward, preference) + later

        values = jax.vmap(value)(jnp.arange(logits.shape[-1]))  # (A,)
        values = jnp.where(logits > MASKED_LOGIT, values, -jnp.inf)
        best = jnp.argmax(values)
        return jnp.where(values[base_action] >= values[best] - TIE, base_action, best)


def rollout_actor(network, params, horizon: int) -> RolloutActor:
    """The rollout improvement of the policy ``(network, params)`` over ``horizon`` steps;
    ``ValueError`` for a network with continuous actions (there is no action set to try)."""
    if getattr(network, "gaussian", None) is not None:
        raise ValueError("rollout improvement tries every action: it needs discrete actions")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    return RolloutActor(Actor(network, params, greedy=True), int(horizon))


__all__ = ["RolloutActor", "rollout_actor"]
