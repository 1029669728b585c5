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

Cost: before step ``t``, ``A`` simulated rollouts of the ``T - 1 - t`` steps left, so about
``A T / 2`` times the network passes of playing the policy (8 x 12 on ``gather-2obj``: 8
actions, 25 steps). Every action is simulated (the batch keeps its shape); those the network
gives probability 0 (the no-op mask) are then not chosen. Discrete actions only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gpbppo.evaluation.episodes import Actor
from gpbppo.preferences import scalarize
from gpbppo.struct import pytree_dataclass, static_field

# an action the network masks has logit -1e9 (``grid_inputs.mask_logits``): well below this
MASKED_LOGIT = -1e8
# returns that differ by less than this are a tie, kept for the base action (the grids'
# returns are sums of at most a few dozen weights: rounding differences are ~1e-6)
TIE = 1e-5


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

        def greedy_step(_, carry):
            obs, state, total = carry
            action = self.base(t, obs, preference, key)
            obs, state, reward, _, _ = env.step(key, state, action, env_params)
            return obs, state, total + scalarize(reward, preference)

        def value(action):
            obs, next_state, reward, _, _ = env.step(key, state, action, env_params)
            # the greedy policy from step t + 1 to the horizon: T - 1 - t steps, a count that
            # is the same for every episode of a batch (they step in lockstep), so the loop
            # runs only those (half the passes of a fixed T - 1 on average)
            start = (obs, next_state, scalarize(reward, preference))
            return jax.lax.fori_loop(0, self.horizon - 1 - t, greedy_step, start)[2]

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
