"""Single episodes traced step by step for the explorer page, by the library's episode runner
(``gpbppo.evaluation.episodes``, one compiled program per scenario).

Three scenarios, all from ``gpbppo.evaluation.scenarios``' definitions:

- ``fixed``: one preference for the whole episode;
- ``time-shift``: a sequence of preferences, switching every ``period`` steps (``shift_schedule``);
- ``region-shift``: before each action, the look-ahead (``scenarios.Lookahead``) mixes the
  preset's region preferences over ``M`` simulated rollouts of ``L`` steps; the return weights
  each item by the preference of the region where it was collected.

A trace holds what the page draws: the initial items, the agent's cell, action, reward vector,
preference in use and region at every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.gathering import ACTION_NAMES
from gpbppo.evaluation.episodes import Actor, Constant, Schedule, run_episodes
from gpbppo.evaluation.scenarios import Lookahead, region_preferences, shift_schedule
from gpbppo.policy import Policy
from gpbppo.preferences import scalarize


def _step_record(env, env_params, step) -> dict:
    """What the page shows of one step: the agent's cell after it, the preference used."""
    return {
        "action": step.action,
        "agent": step.next_state.agent_pos,
        "reward": step.reward,
        "preference": step.preference,
        "region": env.region_of(step.next_state, env_params),
    }


def _trace(policy: Policy, preference, seed: int) -> tuple:
    """One sampled episode of the policy's horizon from ``PRNGKey(seed)``: the initial state
    and the per-step records, batch axis dropped."""
    episodes = run_episodes(
        Actor(policy.network, policy.params),
        policy.env,
        policy.env_params,
        preference,
        jax.random.PRNGKey(seed)[None],
        int(policy.env_params.max_steps),
        _step_record,
    )
    first = jax.tree.map(lambda x: x[0], jax.device_get(episodes))
    return first.initial, first.steps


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
        "return": float(scalarize(rewards, weights).sum()),
    }


def fixed_episode(policy: Policy, preference, seed: int) -> dict:
    """One episode at ``preference (K,)`` from the reset drawn by ``seed``."""
    w = np.asarray(policy.check_preference(preference), np.float32)
    initial, out = _trace(policy, Constant(jnp.asarray(w)), seed)
    horizon = int(policy.env_params.max_steps)
    return _trace_dict(policy, initial, out, "fixed", np.broadcast_to(w, (horizon, len(w))))


def time_shift_episode(
    policy: Policy, sequence, period: int, seed: int, scenario: str = "time-shift"
) -> dict:
    """One episode whose preference walks through ``sequence (S, K)``, ``period`` steps each."""
    horizon = int(policy.env_params.max_steps)
    sequence = np.asarray(policy.check_preference(sequence), np.float32).reshape(
        -1, policy.num_objectives
    )
    schedule, _ = shift_schedule(sequence, period, horizon)
    initial, out = _trace(policy, Schedule(jnp.asarray(schedule)), seed)
    return _trace_dict(policy, initial, out, scenario, schedule)


def region_shift_episode(
    policy: Policy, lookahead: int, rollouts: int, seed: int, start=None
) -> dict:
    """One region-shift episode with ``L = lookahead``, ``M = rollouts`` over the preset's
    region preferences."""
    k = policy.num_objectives
    start = np.full(k, 1.0 / k, np.float32) if start is None else start
    start = np.asarray(policy.check_preference(start), np.float32)
    prefs = region_preferences(policy.env_id)
    source = Lookahead(jnp.asarray(prefs), jnp.asarray(start), rollouts, lookahead)
    initial, out = _trace(policy, source, seed)
    weights = prefs[np.asarray(out["region"])]  # the preference of the collected cell's region
    return _trace_dict(policy, initial, out, "region-shift", weights)
