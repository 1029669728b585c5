"""Steps/s of the gathering ids through Gymnasium: the NumPy face against the JAX one it
replaces (issue 18), both stepped the same way, in the same invocation.

Usage: python benchmarks/gym_face.py [--env gather-2obj] [--steps 200000] [--jax-steps 5000]

Each face runs ``gymnasium.make``-style (``TimeLimit`` and ``OrderEnforcing`` as Gymnasium
wraps a registered id, no env checker) one environment at a time: uniformly random actions
drawn beforehand, a reset whenever an episode ends, every observation materialised. "before"
is the previous ``GatheringGymEnv``: the library's jitted JAX ``step`` dispatched once per
step (kept here, verbatim in its dynamics, as the reference).
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import OrderEnforcing, TimeLimit

from gpbppo import make
from gpbppo.envs.gym_env import GatheringGymEnv


class JaxSteppedGatheringEnv(gymnasium.Env):
    """The Gymnasium face before issue 18: one jitted JAX dispatch per step."""

    def __init__(self, env_id: str = "gather-2obj"):
        self.jax_env, self.jax_params = make(env_id)
        k = self.jax_env.num_objectives
        self.observation_space = spaces.Box(0.0, 1.0, self.jax_env.observation_shape, np.float32)
        self.action_space = spaces.Discrete(self.jax_env.num_actions)
        self.reward_space = spaces.Box(0.0, 1.0, (k,), np.float32)
        self._reset = jax.jit(self.jax_env.reset)
        self._step = jax.jit(self.jax_env.step)
        self._state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        obs, self._state = self._reset(key, self.jax_params)
        return np.asarray(obs, np.float32), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        obs, self._state, reward, terminated, truncated = self._step(
            jax.random.PRNGKey(0), self._state, jnp.asarray(int(action), jnp.int32), self.jax_params
        )
        return (
            np.asarray(obs, np.float32),
            np.asarray(reward),
            bool(terminated),
            bool(truncated),
            {},
        )


def steps_per_second(env: gymnasium.Env, steps: int) -> float:
    """Steps/s of ``steps`` random actions with resets, after a warm-up episode."""
    actions = np.random.default_rng(0).integers(0, env.action_space.n, steps).tolist()
    env.reset(seed=0)
    for action in actions[:100]:  # compile (JAX) and warm caches before timing
        if any(env.step(action)[2:4]):
            env.reset()
    env.reset(seed=1)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def wrapped(env: gymnasium.Env, horizon: int) -> gymnasium.Env:
    """As ``gymnasium.make`` wraps a registered id (the env checker left out: it checks only
    the first step)."""
    return OrderEnforcing(TimeLimit(env, horizon))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument("--steps", type=int, default=200_000, help="steps of the NumPy face")
    parser.add_argument("--jax-steps", type=int, default=5_000, help="steps of the JAX face")
    args = parser.parse_args()
    horizon = int(make(args.env)[1].max_steps)
    before = steps_per_second(wrapped(JaxSteppedGatheringEnv(args.env), horizon), args.jax_steps)
    after = steps_per_second(wrapped(GatheringGymEnv(args.env), horizon), args.steps)
    print(
        f"{args.env} through Gymnasium, one env: before (JAX step per call) {before:,.0f} steps/s"
    )
    print(f"{args.env} through Gymnasium, one env: after (NumPy) {after:,.0f} steps/s")
    print(f"ratio {after / before:.1f}x")


if __name__ == "__main__":
    main()
