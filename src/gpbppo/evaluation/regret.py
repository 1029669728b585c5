"""Where a policy loses against the exact optimum: its regret step by step.

On a gathering episode the optimum ``V*(s, h)`` of a state ``s`` (the agent's cell and the
items left) with ``h`` steps to go is exact (``optimum.optimal_plans``), and the environment is
deterministic, so ``V*(s_t, T - t) >= w . r_t + V*(s_{t+1}, T - t - 1)`` at every step, with
equality on some optimal plan. The difference,

    regret_t = V*(s_t, T - t) - w . r_t - V*(s_{t+1}, T - t - 1)  >= 0,

is what step ``t`` gave away: 0 where the action keeps some optimal plan open, otherwise the
optimum it closed. The regrets of an episode sum to ``V*(s_0, T) - return`` (the terms
telescope, ``V*(s_T, 0) = 0``): the gap to the optimum, split over the steps where it opened.
Summed by step index over episodes, they tell whether a policy loses its points in the opening
choice of a route, steadily along it, or in the end game.

Cost: one ``optimal_plans`` per step index over the ``E`` states reached there (``T``
calls), a few seconds per 1000 gather-2obj episodes per step; the states late in an episode
have few items within reach and are cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import (
    evaluation_episode_keys,
    optimal_plans,
    preference_weights,
)
from gpbppo.preferences import validate_preference


def record_layout(env, env_params, step):
    """``run_episodes``' record: the agent's cell ``(2,)`` and the items ``(H, W)`` before the
    step, and the reward vector ``(K,)`` it earned."""
    return step.state.agent_pos, step.state.items, step.reward


def values_to_go(
    walls: np.ndarray, agent_pos: np.ndarray, items: np.ndarray, preference, horizon: int
) -> np.ndarray:
    """``V*(s_t, T - t)`` of the states of ``E`` episodes at every step.

    Args:
        walls: ``(H, W)`` bool.
        agent_pos: ``(E, T, 2)`` the agent's cell before step ``t``.
        items: ``(E, T, H, W)`` 0 or ``k + 1`` (``EnvState.items``) before step ``t``.
        preference: ``(K,)``, on the simplex: an item of objective ``k`` is worth ``w_k``.
        horizon: ``T``, the episode's steps (``agent_pos.shape[1]``).

    Returns ``(E, T + 1)`` float64; the last column, no step to go, is 0.
    """
    agent_pos, items = np.asarray(agent_pos), np.asarray(items)
    episodes, steps = agent_pos.shape[:2]
    if steps != horizon:
        raise ValueError(f"the states cover {steps} steps, the horizon is {horizon}")
    weights = preference_weights(items, np.asarray(preference, np.float64))
    values = np.zeros((episodes, steps + 1))
    for t in range(steps):
        plans = optimal_plans(walls, agent_pos[:, t], items[:, t], weights[:, t], horizon - t)
        values[:, t] = plans.returns
    return values


def step_regrets(values: np.ndarray, rewards: np.ndarray, preference) -> np.ndarray:
    """``regret_t = V*(s_t) - w . r_t - V*(s_{t+1})`` ``(E, T)`` from ``values (E, T + 1)``
    (``values_to_go``) and the reward vectors ``rewards (E, T, K)``."""
    gains = np.asarray(rewards, np.float64) @ np.asarray(preference, np.float64)
    return values[:, :-1] - gains - values[:, 1:]


@dataclass(frozen=True)
class StepRegrets:
    """A policy's episodes at one preference, their optimum and the regret of every step.

    Attributes:
        preference: ``(K,)``.
        returns: ``(E,)`` the scalarised return of each episode.
        optimum: ``(E,)`` ``V*(s_0, T)``, the episode's exact optimum.
        regrets: ``(E, T)`` ``regret_t``; each row sums to ``optimum - returns``.
    """

    preference: np.ndarray
    returns: np.ndarray
    optimum: np.ndarray
    regrets: np.ndarray

    def by_step(self) -> np.ndarray:
        """``(T,)`` the mean regret of step ``t`` over the episodes."""
        return self.regrets.mean(0)

    def summary(self, parts: int = 4) -> dict:
        """The paired % of the optimum, the share of episodes played optimally, the steps that
        gave something away per episode, and each of ``parts`` equal spans of the episode's
        share of the gap (those shares sum to 1)."""
        gap = self.regrets.sum()
        spans = np.array_split(self.regrets, parts, axis=1)
        lossy = self.regrets > 1e-9
        return {
            "preference": [float(x) for x in self.preference],
            "fraction_of_optimum": float(self.returns.mean() / self.optimum.mean()),
            "optimal_episodes": float((~lossy.any(1)).mean()),
            "lossy_steps": float(lossy.sum(1).mean()),
            "regret_per_lossy_step": float(self.regrets[lossy].mean()) if lossy.any() else 0.0,
            "gap_share_by_span": [float(s.sum() / gap) if gap > 0 else 0.0 for s in spans],
            "span_steps": [int(s.shape[1]) for s in spans],
        }


def regrets_of_policy(
    policy, preference, episodes: int, key: jax.Array, greedy: bool = False, index: int = 0
) -> StepRegrets:
    """Play ``episodes`` episodes of a gathering ``policy`` at ``preference`` (sampled actions,
    or the most likely with ``greedy``) on the episodes ``gpbppo evaluate`` plays from ``key``
    at the ``index``-th preference of its list, and split each one's gap to the optimum over
    its steps."""
    env, env_params = policy.env, policy.env_params
    w = validate_preference(np.asarray(preference, np.float32), env.num_objectives)
    horizon = int(env_params.max_steps)
    keys = evaluation_episode_keys(key, 1, episodes, first_index=index)[0]
    out = run_episodes(
        Actor(policy.network, policy.params, greedy=greedy),
        env,
        env_params,
        Constant(jnp.broadcast_to(jnp.asarray(w), (episodes, env.num_objectives))),
        keys,
        horizon,
        record=record_layout,
        preference_axis=0,
    )
    agent_pos, items, rewards = (np.asarray(x) for x in out.steps)
    values = values_to_go(np.asarray(env_params.walls), agent_pos, items, w, horizon)
    regrets = step_regrets(values, rewards, w)
    returns = np.asarray(out.objective_rewards, np.float64) @ w.astype(np.float64)
    return StepRegrets(preference=w, returns=returns, optimum=values[:, 0], regrets=regrets)


__all__ = [
    "StepRegrets",
    "record_layout",
    "regrets_of_policy",
    "step_regrets",
    "values_to_go",
]
