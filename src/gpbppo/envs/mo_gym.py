"""MO-Gymnasium environments on the host, for the trainer's host-side rollout path.

``host_spec(id)`` describes any MO-Gymnasium environment with a discrete or a 1-D ``Box``
(continuous) action space and a vector (1-D ``Box``) observation: the shapes and bounds the
network is built from. The MuJoCo environments (``mo-halfcheetah-v5``, ``mo-hopper-2obj-v5``,
...) need the mujoco extra (``pip install 'gpbppo[mujoco]'``).
``HostVectorEnv`` is MO-Gymnasium's ``MOSyncVectorEnv`` with *same-step* auto-reset (where an
episode ends, ``step`` returns the next episode's first observation and the observation the
transition reached in ``info["final_obs"]``), which is what the JAX rollout does: the learner
sees the same kind of trajectory from either path. (MO-Gymnasium's own vector envs reset on
the step *after* the end, which would put a transition-less step in every episode.)
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np

from gpbppo.envs.kinds import UnknownEnvironment


def _gymnasium():
    try:
        import gymnasium
        import mo_gymnasium
    except ImportError as err:
        raise ImportError(
            "MO-Gymnasium environments need the gym extra: pip install 'gpbppo[gym]'"
        ) from err
    return gymnasium, mo_gymnasium


@dataclass(frozen=True)
class HostEnvSpec:
    """The static facts of a host environment (hashable: it configures the network).

    ``observation_low/high (D,)`` are the observation space's bounds; ``max_episode_steps`` its
    registered time limit (``None`` if it has none). ``action_shape`` is ``()`` for a discrete
    action space of ``num_actions`` actions, ``(A,)`` for a continuous one (a ``Box`` whose
    bounds are ``action_low/high (A,)``; ``num_actions`` is then ``A``).
    """

    env_id: str
    num_actions: int
    num_objectives: int
    observation_shape: tuple[int, ...]
    observation_low: tuple[float, ...]
    observation_high: tuple[float, ...]
    max_episode_steps: int | None
    action_shape: tuple[int, ...] = ()
    action_low: tuple[float, ...] = ()
    action_high: tuple[float, ...] = ()

    @property
    def continuous(self) -> bool:
        """Whether the actions are vectors (a ``Box`` action space)."""
        return bool(self.action_shape)

    def make(self, **kwargs):
        """One MO-Gymnasium environment of this id."""
        return _gymnasium()[1].make(self.env_id, **kwargs)

    def env_action(self, action):
        """What one environment is stepped with for the policy's ``action``: the ``int`` of a
        discrete one; a continuous one ``(A,)`` clipped to the space's bounds (a Gaussian's
        samples are unbounded; PPO's log-probability is of the unclipped sample)."""
        if not self.continuous:
            return int(action)
        return np.clip(np.asarray(action, np.float32), self.action_low, self.action_high)


def host_spec(env_id: str) -> HostEnvSpec:
    """The spec of a registered MO-Gymnasium id; ``ValueError`` naming what does not fit
    (``UnknownEnvironment`` if Gymnasium has no such id)."""
    gymnasium, mo_gymnasium = _gymnasium()
    if env_id not in gymnasium.registry:
        close = difflib.get_close_matches(env_id, list(gymnasium.registry), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownEnvironment(f"unknown environment id {env_id!r}{hint}")
    try:
        env = mo_gymnasium.make(env_id)
    except gymnasium.error.DependencyNotInstalled as err:
        if "mujoco" in str(err).lower():
            err = "MuJoCo is not installed: pip install 'gpbppo[mujoco]'"
        raise ValueError(f"{env_id} cannot be made: {err}") from None
    try:
        reward_space = getattr(env.unwrapped, "reward_space", None)
        if reward_space is None:
            raise ValueError(f"{env_id} is not a multi-objective environment (no reward_space)")
        actions = env.action_space
        box = isinstance(actions, gymnasium.spaces.Box) and len(actions.shape) == 1
        if not (isinstance(actions, gymnasium.spaces.Discrete) or box):
            raise ValueError(
                f"{env_id} has action space {actions}; GPB PPO needs a Discrete one or a 1-D "
                "Box (continuous actions)"
            )
        space = env.observation_space
        if not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1:
            raise ValueError(
                f"{env_id} has observation space {space}; the host path needs a 1-D Box "
                "(vector observations, for the MLP trunk)"
            )
        low = np.where(np.isfinite(space.low), space.low, -1.0).astype(float)
        high = np.where(np.isfinite(space.high), space.high, 1.0).astype(float)
        continuous = {}
        if box:
            continuous = dict(
                action_shape=tuple(int(d) for d in actions.shape),
                action_low=tuple(float(v) for v in actions.low),
                action_high=tuple(float(v) for v in actions.high),
            )
        return HostEnvSpec(
            env_id=env_id,
            num_actions=int(actions.shape[0] if box else actions.n),
            num_objectives=int(reward_space.shape[0]),
            observation_shape=tuple(int(d) for d in space.shape),
            observation_low=tuple(low.tolist()),
            observation_high=tuple(high.tolist()),
            max_episode_steps=env.spec.max_episode_steps if env.spec else None,
            **continuous,
        )
    finally:
        env.close()


def _vector_base():
    _gymnasium()  # the message naming the extra, if MO-Gymnasium is missing
    from mo_gymnasium.wrappers.vector import MOSyncVectorEnv

    return MOSyncVectorEnv


class HostVectorEnv(_vector_base()):
    """``num_envs`` copies of a MO-Gymnasium env stepped in turn, reset on the same step.

    ``reset(seed=s)`` seeds copy ``i`` with ``s + i`` (and NumPy's global generator with ``s``,
    which some MO-Gymnasium environments draw from). ``step(actions (N,) or (N, A))`` (each
    passed through ``HostEnvSpec.env_action``) returns ``(obs
    (N, D) float32, rewards (N, K) float32, terminated (N,), truncated (N,), info)`` with
    ``info["final_obs"] (N, D)``: the observation each transition reached (equal to ``obs``
    where the episode goes on).
    """

    def __init__(self, spec: HostEnvSpec, num_envs: int):
        super().__init__([spec.make for _ in range(num_envs)])
        self.spec_ = spec

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            # some environments (minecart's mines and ore draws) use NumPy's global generator
            np.random.seed(seed)
        obs, info = super().reset(seed=seed, options=options)
        return np.asarray(obs, np.float32), info

    def step(self, actions):
        obs = np.empty((self.num_envs, *self.spec_.observation_shape), np.float32)
        final = np.empty_like(obs)
        rewards = np.empty((self.num_envs, self.spec_.num_objectives), np.float32)
        terminated = np.empty(self.num_envs, bool)
        truncated = np.empty(self.num_envs, bool)
        for i, (env, action) in enumerate(zip(self.envs, np.asarray(actions), strict=True)):
            o, r, terminated[i], truncated[i], _ = env.step(self.spec_.env_action(action))
            rewards[i], final[i] = r, o
            if terminated[i] or truncated[i]:
                o, _ = env.reset()
            obs[i] = o
        return obs, rewards, terminated, truncated, {"final_obs": final}
