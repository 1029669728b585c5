"""Single episodes traced step by step for the explorer page (one compiled program each).

Three scenarios, all from ``gpbppo.evaluation.scenarios``' definitions:

- ``fixed``: one preference for the whole episode;
- ``time-shift``: a sequence of preferences, switching every ``period`` steps (``shift_schedule``);
- ``region-shift``: before each action, ``lookahead_preference`` mixes the regions' preferences
  over ``M`` simulated rollouts of ``L`` steps; the return weights each item by the preference
  of the region where it was collected.

A trace holds what the page draws: the initial items, the agent's cell, action, reward vector,
preference in use and region at every step.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.gathering import ACTION_NAMES
from gpbppo.evaluation.scenarios import act, lookahead_preference, shift_schedule
from gpbppo.policy import Policy


def _step_record(env, env_params, state, action, reward, preference) -> dict:
    """What the page shows of one step: the agent's cell after it, the preference used."""
    return {
        "action": action,
        "agent": state.agent_pos,
        "reward": reward,
        "preference": preference,
        "region": env.region_of(state, env_params),
    }


@partial(jax.jit, static_argnames=("network", "env"))
def _trace_schedule(network, env, params, env_params, schedule, key):
    """Follow ``schedule (T, K)``; returns the initial state and per-step outputs."""
    reset_key, key = jax.random.split(key)
    obs, state = env.reset(reset_key, env_params)

    def step(carry, inputs):
        obs, state = carry
        w, step_key = inputs
        action = act(network, params, obs, w, step_key, greedy=False)
        obs, state, reward, _, _ = env.step(step_key, state, action, env_params)
        return (obs, state), _step_record(env, env_params, state, action, reward, w)

    keys = jax.random.split(key, schedule.shape[0])
    _, out = jax.lax.scan(step, (obs, state), (schedule, keys))
    return state, out


@partial(jax.jit, static_argnames=("network", "env", "horizon", "rollouts", "length"))
def _trace_region(network, env, horizon, rollouts, length, params, env_params, start, key):
    """The region-shift scenario's episode (as ``region_shift_episodes``), traced."""
    reset_key, key = jax.random.split(key)
    _, state = env.reset(reset_key, env_params)

    def step(carry, step_key):
        state, preference = carry
        look_key, act_key = jax.random.split(step_key)
        preference = lookahead_preference(
            network, params, env, env_params, state, preference, look_key, rollouts, length
        )
        obs = env.observe(state, env_params)
        action = act(network, params, obs, preference, act_key, greedy=False)
        _, state, reward, _, _ = env.step(act_key, state, action, env_params)
        record = _step_record(env, env_params, state, action, reward, preference)
        return (state, preference), record

    initial = state
    _, out = jax.lax.scan(step, (state, start), jax.random.split(key, horizon))
    return initial, out


def _trace_dict(policy: Policy, initial, out, scenario: str, weights: np.ndarray) -> dict:
    """JSON-ready trace; ``weights (T, K)`` scalarise each step's reward for the return."""
    out = jax.device_get(out)
    rewards = np.asarray(out["reward"], np.float64)
    totals = rewards.sum(0)
    cumulative = np.cumsum(rewards, 0)
    return {
        "scenario": scenario,
        "initial": {
            "agent": np.asarray(initial.agent_pos).tolist(),
            "items": np.asarray(initial.items).tolist(),
        },
        "steps": [
            {
                "action": int(out["action"][t]),
                "action_name": ACTION_NAMES[int(out["action"][t])],
                "agent": np.asarray(out["agent"][t]).tolist(),
                "reward": rewards[t].tolist(),
                "cumulative": cumulative[t].tolist(),
                "preference": np.round(np.asarray(out["preference"][t], np.float64), 4).tolist(),
                "region": int(out["region"][t]),
            }
            for t in range(len(rewards))
        ],
        "objective_totals": totals.tolist(),
        "return": float((rewards * weights).sum()),
    }


def fixed_episode(policy: Policy, preference, seed: int) -> dict:
    """One episode at ``preference (K,)`` from the reset drawn by ``seed``."""
    w = np.asarray(policy.check_preference(preference), np.float32)
    horizon = int(policy.env_params.max_steps)
    return time_shift_episode(policy, w[None], horizon, seed, scenario="fixed")


def time_shift_episode(
    policy: Policy, sequence, period: int, seed: int, scenario: str = "time-shift"
) -> dict:
    """One episode whose preference walks through ``sequence (S, K)``, ``period`` steps each."""
    horizon = int(policy.env_params.max_steps)
    sequence = np.asarray(policy.check_preference(sequence), np.float32).reshape(
        -1, policy.num_objectives
    )
    schedule, _ = shift_schedule(sequence, period, horizon)
    env_params = policy.env_params.replace(max_steps=jnp.asarray(horizon + 1, jnp.int32))
    initial, out = _trace_schedule(
        policy.network,
        policy.env,
        policy.params,
        env_params,
        jnp.asarray(schedule),
        jax.random.PRNGKey(seed),
    )
    return _trace_dict(policy, initial, out, scenario, schedule)


def region_shift_episode(
    policy: Policy, lookahead: int, rollouts: int, seed: int, start=None
) -> dict:
    """One region-shift episode with ``L = lookahead``, ``M = rollouts``."""
    horizon = int(policy.env_params.max_steps)
    k = policy.num_objectives
    start = np.full(k, 1.0 / k, np.float32) if start is None else start
    start = np.asarray(policy.check_preference(start), np.float32)
    env_params = policy.env_params.replace(max_steps=jnp.asarray(horizon + 1, jnp.int32))
    initial, out = _trace_region(
        policy.network,
        policy.env,
        horizon,
        rollouts,
        lookahead,
        policy.params,
        env_params,
        jnp.asarray(start),
        jax.random.PRNGKey(seed),
    )
    regions = np.asarray(out["region"])
    weights = np.asarray(policy.env_params.region_preferences)[regions]  # collected cell's
    return _trace_dict(policy, initial, out, "region-shift", weights)
