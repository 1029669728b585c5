"""Episodes stepped one step at a time from Python: the one host-side episode loop.

Two callers step environments from the host rather than inside a compiled scan:
MORL-Baselines' protocol (``evaluation.mo``) on MO-Gymnasium's vector environments, and
``gpbppo play``, which draws a gathering episode frame by frame. Both hand ``run_host_episodes``
a vector environment (``reset(seed=) -> (obs (N, ...), info)``, ``step(actions (N,)) -> (obs,
rewards (N, K), terminated (N,), truncated (N,), info)``) and an ``act(obs, preferences (N, K))
-> actions (N,)``; ``JaxHostEnv`` puts one functional JAX environment behind that interface.
(Training's host rollout, ``ppo.host``, collects fixed-length trajectories for the learner
instead of whole episodes.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm


@dataclass(frozen=True)
class HostReturns:
    """Mean vector returns per environment over the episodes run.

    Attributes:
        objective_returns: ``(N, K)`` undiscounted sum of reward vectors, mean over episodes.
        discounted_objective_returns: ``(N, K)`` ``sum_t gamma^t r_t``, mean over episodes.
    """

    objective_returns: np.ndarray
    discounted_objective_returns: np.ndarray


def run_host_episodes(
    envs,
    act: Callable[[object, np.ndarray], np.ndarray],
    preferences: np.ndarray,
    episodes: int = 1,
    gamma: float = 1.0,
    seed: int | None = None,
    progress: bool = False,
) -> HostReturns:
    """Run ``episodes`` rounds of one episode in each of ``envs``' ``N`` copies, copy ``i``
    acting at ``preferences[i]`` (``(N, K)``) through ``act(obs, preferences) -> actions``.

    A round lasts until every copy's episode has ended (terminated or truncated); a copy that
    ends early is stepped on (``envs`` may auto-reset) but no longer counted. Every round
    starts from a reset, the first one seeded with ``seed``.
    """
    preferences = np.asarray(preferences)
    num_envs = len(preferences)
    total = np.zeros(preferences.shape)  # (N, K)
    discounted = np.zeros_like(total)
    for episode in tqdm(range(episodes), desc="evaluate", disable=not progress, leave=False):
        # envs that ended early are some steps into a new episode: restart them all
        obs, _ = envs.reset(seed=seed) if episode == 0 else envs.reset()
        active = np.ones(num_envs, bool)
        scale = np.ones(num_envs)
        while active.any():
            obs, reward, terminated, truncated, _ = envs.step(act(obs, preferences))
            total[active] += reward[active]
            discounted[active] += scale[active, None] * reward[active]
            scale *= gamma
            active &= ~(terminated | truncated)
    return HostReturns(total / episodes, discounted / episodes)


class JaxHostEnv:
    """One functional JAX environment (``reset(key, params)``, ``step(key, state, action,
    params)``) as a host vector environment of one copy, recording its trajectory.

    The episode's keys form one chain from ``PRNGKey(seed)``: ``key, reset_key = split(key)``
    for the reset, then ``key, step_key = split(key)`` before each step. ``step_key`` is public
    because the coming step's action is drawn with it too (the policy and the environment
    share each step's key). The episode is truncated after ``horizon`` steps, whatever the
    environment's own time limit. ``states`` (``T + 1``), ``actions`` and ``rewards`` (``T``
    arrays ``(K,)``) hold the trajectory since the last reset.
    """

    def __init__(self, env, env_params, horizon: int):
        self.env, self.env_params, self.horizon = env, env_params, int(horizon)
        self._step = jax.jit(env.step)
        self.key = self.step_key = None
        self.states, self.actions, self.rewards = [], [], []

    def reset(self, *, seed: int = 0):
        """``(obs (1, ...), info)`` of a new episode drawn by ``seed``."""
        key, reset_key = jax.random.split(jax.random.PRNGKey(seed))
        obs, state = self.env.reset(reset_key, self.env_params)
        self.key, self.step_key = jax.random.split(key)
        self.states, self.actions, self.rewards = [state], [], []
        return obs[None], {}

    def step(self, actions):
        """Step with ``actions[0]``: ``(obs (1, ...), rewards (1, K), terminated (1,),
        truncated (1,), info)``."""
        action = int(np.asarray(actions)[0])
        obs, state, reward, terminated, _ = self._step(
            self.step_key, self.states[-1], jnp.asarray(action), self.env_params
        )
        self.key, self.step_key = jax.random.split(self.key)
        reward = np.asarray(reward)
        self.states.append(state)
        self.actions.append(action)
        self.rewards.append(reward)
        truncated = len(self.actions) >= self.horizon
        return (
            obs[None],
            reward[None],
            np.asarray(terminated, bool)[None],
            np.array([truncated]),
            {},
        )
