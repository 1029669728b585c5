"""The one JAX episode runner: a batch of episodes as one jitted ``lax.scan``, vmapped.

Every JAX episode loop of the library is a call of ``run_episodes``: evaluation
(``rollout.evaluate``), the time- and region-shift scenarios (``scenarios``), recorded
demonstrations (``alignment.demos``) and the explorer's traces (``explorer.episodes``). The
look-ahead rollouts of the region shift step through the same loop (``simulate``); the greedy
continuations of the rollout improvement (``planning``) step a loop of their own, whose length,
the steps left to the horizon, is known only while the episode runs. A call says

- who acts: an ``Actor`` (network and parameters, sampled or greedy; optionally a stack of
  policies switched per step, as standard PPO in the time shift), or an actor that simulates
  from the state before it acts (``planning.RolloutActor``); either is called as
  ``actor(t, obs, preference, key, state, env, env_params) -> action``;
- what preference the agent is given at step ``t`` in state ``s``: a preference source,
  ``Constant``, ``Schedule`` or the region shift's ``scenarios.Lookahead``;
- what to record per step: a ``record(env, env_params, step) -> pytree`` function of a ``Step``,
  or nothing (the summed reward vector only).

Randomness, the same for every caller: an episode's key splits into ``(reset_key, key)``,
``key`` into one key per step; a step's key draws the action (and is passed to ``env.step``),
unless the preference source draws randomness (``uses_key``), which then gets the first half of
``split(step_key)`` and the action the second.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, ClassVar, Protocol

import jax
import jax.numpy as jnp

from gpbppo.networks import action_distribution
from gpbppo.struct import pytree_dataclass, static_field


def act(network, params, obs, preference, key, greedy: bool) -> jax.Array:
    """One action for one observation ``(*obs_shape)`` at ``preference (K,)``: sampled from the
    network's action distribution, or its mode with ``greedy``."""
    dist_params, _ = network.apply(params, obs[None], preference[None])
    dist = action_distribution(network, dist_params)
    action = dist.mode() if greedy else dist.sample(key)
    return action[0]


def without_truncation(env_params, horizon: int):
    """``env_params`` whose time limit lies past ``horizon``: the runner's scan, not the
    environment, ends an episode after ``horizon`` steps, whatever horizon it was trained with."""
    return env_params.replace(max_steps=jnp.asarray(horizon + 1, jnp.int32))


# ----------------------------------------------------------------------------- who acts
@pytree_dataclass
class Actor:
    """The acting policy.

    Attributes:
        network: the ``ActorCritic`` (static: the runner compiles once per architecture).
        params: its parameters, or with ``policy_index`` a stack with a leading policy axis.
        greedy: take the most likely action instead of sampling (static).
        policy_index: ``(T,)`` int32, the policy of the stack that acts at step ``t``; None for
            one policy.
    """

    network: Any = static_field()
    params: Any
    greedy: bool = static_field(default=False)
    policy_index: jax.Array | None = None

    def __call__(self, t, obs, preference, key, state=None, env=None, env_params=None):
        # the state and environment are for actors that simulate (``planning.RolloutActor``)
        params = self.params
        if self.policy_index is not None:
            params = jax.tree.map(lambda p: p[self.policy_index[t]], params)
        return act(self.network, params, obs, preference, key, self.greedy)


# ---------------------------------------------------------------- what the agent is given
class PreferenceSource(Protocol):
    """The preference ``(K,)`` the agent acts under at step ``t`` in ``state``.

    ``previous`` is the one it acted under at the step before (``initial()`` at step 0); ``key``
    is None unless ``uses_key``; ``actor``, ``env`` and ``env_params`` are the episode's, for
    sources that simulate (the look-ahead).
    """

    uses_key: ClassVar[bool]

    def initial(self) -> jax.Array: ...

    def __call__(self, t, state, previous, key, actor, env, env_params) -> jax.Array: ...


@pytree_dataclass
class Constant:
    """The same ``preference (K,)`` at every step."""

    preference: jax.Array
    uses_key: ClassVar[bool] = False

    def initial(self) -> jax.Array:
        return self.preference

    def __call__(self, t, state, previous, key, actor, env, env_params) -> jax.Array:
        return self.preference


@pytree_dataclass
class Schedule:
    """``preferences[t]`` at step ``t``; ``preferences (T, K)`` covers the whole horizon."""

    preferences: jax.Array
    uses_key: ClassVar[bool] = False

    def initial(self) -> jax.Array:
        return self.preferences[0]

    def __call__(self, t, state, previous, key, actor, env, env_params) -> jax.Array:
        return self.preferences[t]


# --------------------------------------------------------------------------- what to record
@pytree_dataclass
class Step:
    """One transition, as a ``record`` function sees it.

    Attributes:
        t: scalar int32, the step index.
        observation: the observation before the action.
        state: the environment state before the action.
        preference: ``(K,)`` the preference the agent acted under.
        action: scalar int32.
        reward: ``(K,)`` the reward vector.
        next_state: the state after the action.
        done: scalar bool, ``terminated | truncated``.
    """

    t: jax.Array
    observation: jax.Array
    state: Any
    preference: jax.Array
    action: jax.Array
    reward: jax.Array
    next_state: Any
    done: jax.Array


Record = Callable[[Any, Any, Step], Any]


@pytree_dataclass
class Episodes:
    """Outcomes of ``E`` episodes of ``T`` steps.

    Attributes:
        initial: the states after reset, leaves ``(E, ...)``.
        objective_rewards: ``(E, K)`` the summed reward vector, counted until an episode
            terminates (the MO-Gymnasium ports do; the grids run all ``T`` steps).
        rewards_to_last_gain: ``(E, K)`` the summed reward vector up to and including the
            episode's last step of positive scalarised reward ``w_t . r_t`` (zeros without
            one). On the gathering grids its objectives of weight 0 count the worthless items
            collected *on the way* to the items of value, as the optimal plans' counts do,
            and not those walked into after the last item of value (where every item is
            worthless and, with the no-op actions masked, the agent must keep moving).
        steps: the ``record`` function's pytree per step, leaves ``(E, T, ...)``; None without.
    """

    initial: Any
    objective_rewards: jax.Array
    rewards_to_last_gain: jax.Array
    steps: Any = None


def _scan(actor, env, env_params, preference, obs, state, keys, record):
    """One step per key ``(n,)`` from ``(obs, state)``: the final summed reward vector, the
    one up to the last step of positive ``w . r`` (``Episodes.rewards_to_last_gain``) and the
    records ``(n, ...)``."""

    def step(carry, inputs):
        obs, state, previous, total, to_gain, alive = carry
        t, step_key = inputs
        if preference.uses_key:
            preference_key, action_key = jax.random.split(step_key)
        else:
            preference_key, action_key = None, step_key
        w = preference(t, state, previous, preference_key, actor, env, env_params)
        action = actor(t, obs, w, action_key, state, env, env_params)
        next_obs, next_state, reward, terminated, truncated = env.step(
            action_key, state, action, env_params
        )
        done = terminated | truncated
        # environments that terminate (the MO-Gymnasium ports) stop counting at the end
        total = total + jnp.where(alive, reward, 0.0)
        to_gain = jnp.where(alive & (jnp.dot(w, reward) > 0), total, to_gain)
        out = None
        if record is not None:
            out = record(env, env_params, Step(t, obs, state, w, action, reward, next_state, done))
        return (next_obs, next_state, w, total, to_gain, alive & ~done), out

    total = jnp.zeros((env.num_objectives,), jnp.float32)
    carry = (obs, state, preference.initial(), total, total, jnp.ones((), bool))
    steps = jnp.arange(keys.shape[0], dtype=jnp.int32)
    (_, _, _, total, to_gain, _), out = jax.lax.scan(step, carry, (steps, keys))
    return total, to_gain, out


def simulate(actor, env, env_params, preference, state, keys, record):
    """Steps from ``state`` (no reset), one per key ``(n,)``: the records ``(n, ...)``. Traced
    code only (the look-ahead rollouts); the environment's own time limit is ignored."""
    _, _, out = _scan(
        actor, env, env_params, preference, env.observe(state, env_params), state, keys, record
    )
    return out


@partial(jax.jit, static_argnames=("env", "horizon", "record", "preference_axis"))
def run_episodes(
    actor: Actor,
    env,
    env_params,
    preference: PreferenceSource,
    keys: jax.Array,
    horizon: int,
    record: Record | None = None,
    preference_axis: int | None = None,
) -> Episodes:
    """Run one episode of ``horizon`` steps per key of ``keys (E,)``, all in one program.

    ``preference_axis=0`` gives every episode its own preference source (its leaves have a
    leading ``E`` axis, e.g. ``Constant(preferences (E, K))``); None shares one. ``record``
    must be a module-level function (it is a static argument: one compile per function).
    Compiled once per architecture, environment, horizon, record and shape, whatever the
    parameters.
    """
    env_params = without_truncation(env_params, horizon)

    def episode(key, preference):
        reset_key, key = jax.random.split(key)
        obs, state = env.reset(reset_key, env_params)
        keys = jax.random.split(key, horizon)
        total, to_gain, steps = _scan(actor, env, env_params, preference, obs, state, keys, record)
        return Episodes(
            initial=state, objective_rewards=total, rewards_to_last_gain=to_gain, steps=steps
        )

    return jax.vmap(episode, in_axes=(0, preference_axis))(keys, preference)
