"""The host-side rollout path: MO-Gymnasium vector environments feeding the same learner.

``HostPPO`` is ``PPO`` whose envs live in Python (``envs.mo_gym.HostVectorEnv``), the trainer
``ppo.factory.make_trainer`` builds for an environment of kind "host". Each rollout
step is one compiled ``act`` (the shared ``policy_step``, plus the previous step's ``record``),
then the envs' step on the host; the rollout's ``batch`` and ``learn`` are the same compiled
functions the JAX path runs. So GPB PPO and standard PPO, preference sampling and resampling,
GAE and the losses are one code path on both.

The envs are created and reset on the first ``run``, from a seed drawn from the runner's key:
a run is reproducible from its seed. Their state is not part of a checkpoint: a resumed run
starts fresh episodes (its parameters, optimiser state and counters resume exactly).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.kinds import HOST
from gpbppo.envs.mo_gym import HostVectorEnv
from gpbppo.ppo.state import RunnerState, Transition
from gpbppo.ppo.train import PPO


@dataclass(frozen=True, eq=False)
class HostPPO(PPO):
    """``PPO`` over ``config.num_envs`` MO-Gymnasium envs stepped on the host."""

    _live: dict = field(default_factory=dict, repr=False)  # the vector env, once created

    rollout: ClassVar[str] = HOST

    def init_envs(self, key: jax.Array) -> tuple[jax.Array, Any]:
        """Placeholder observations: the host envs are reset when ``run`` first needs them."""
        obs = jnp.zeros((self.config.num_envs, *self.env.observation_shape), jnp.float32)
        return obs, None

    @property
    def envs(self) -> HostVectorEnv | None:
        return self._live.get("envs")

    def close(self) -> None:
        if self.envs is not None:
            self.envs.close()
            self._live.clear()

    def _start(self, runner: RunnerState) -> RunnerState:
        """Create and reset the envs (seeded from the runner's key); the running episodes'
        sums restart with them."""
        seed = int(jax.random.randint(jax.random.fold_in(runner.key, 1), (), 0, 2**31 - 1))
        np.random.seed(seed)  # some environments (minecart) are built from NumPy's global one
        envs = HostVectorEnv(self.env, self.config.num_envs)
        obs, _ = envs.reset(seed=seed)
        self._live["envs"] = envs
        return runner.replace(
            obs=jnp.asarray(obs),
            episode_return=jnp.zeros_like(runner.episode_return),
            episode_rewards=jnp.zeros_like(runner.episode_rewards),
            episode_length=jnp.zeros_like(runner.episode_length),
        )

    # ----------------------------------------------------------- compiled
    @cached_property
    def _act(self):
        """``act(runner, acted, stepped, pref_key) -> (runner, transition, acted', pref_key')``
        in one compiled call: ``record`` the previous host step (``acted = policy_step``
        outputs, ``stepped`` the envs' results; both None before the first step, then no
        transition), then ``policy_step`` for the next actions."""

        def act(runner: RunnerState, acted, stepped, pref_key):
            transition = None
            if stepped is not None:
                runner, transition = self.record(runner, acted, stepped, pref_key)
            key, act_key, _, pref_key = jax.random.split(runner.key, 4)  # as the JAX path
            acted = self.policy_step(runner.params, runner.obs, runner.preference, act_key)
            return runner.replace(key=key), transition, acted, pref_key

        return jax.jit(act)

    @cached_property
    def _finish(self):
        """The last step's ``record`` (no next action needed), then ``batch`` and ``learn``."""

        def finish(runner, acted, stepped, pref_key, transitions: Transition):
            runner, last = self.record(runner, acted, stepped, pref_key)
            if transitions is None:  # num_steps == 1
                traj = jax.tree.map(lambda x: x[None], last)
            else:
                traj = jax.tree.map(
                    lambda xs, x: jnp.concatenate([xs, x[None]]), transitions, last
                )  # (T, N, ...)
            runner, batch, rollout_metrics = self.batch(runner, traj)
            runner, metrics = self.learn(runner, batch)
            return runner, {**rollout_metrics, **metrics}

        return jax.jit(finish)

    # --------------------------------------------------------------- loops
    def update(self, runner: RunnerState, _=None) -> tuple[RunnerState, dict]:
        """One PPO update: ``num_steps`` host steps of every env, then the compiled learner."""
        if self.envs is None:
            runner = self._start(runner)
        envs, transitions = self.envs, []
        runner, _, acted, pref_key = self._act(runner, None, None, None)
        for t in range(self.config.num_steps):
            obs, reward, terminated, truncated, info = envs.step(np.asarray(acted[0]))
            stepped = (obs, reward, terminated, truncated, info["final_obs"])
            if t == self.config.num_steps - 1:
                break
            runner, transition, acted, pref_key = self._act(runner, acted, stepped, pref_key)
            transitions.append(transition)
        stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *transitions) if transitions else None
        return self._finish(runner, acted, stepped, pref_key, stacked)

    def run(self, runner: RunnerState, num_updates: int) -> tuple[RunnerState, dict]:
        """``num_updates`` updates; metrics stacked ``(num_updates, ...)`` as ``PPO.run``."""
        rows = []
        for _ in range(num_updates):
            runner, metrics = self.update(runner)
            rows.append(metrics)
        return runner, jax.tree.map(lambda *xs: jnp.stack(xs), *rows)

    def run_many(self, runners: RunnerState, num_updates: int):
        raise ValueError(
            f"{self.config.env_id} is stepped on the host: its runs train one at a time "
            "(several seeds or preferences in one program need a JAX environment)"
        )
