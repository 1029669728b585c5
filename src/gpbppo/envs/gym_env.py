"""The gathering environments as Gymnasium / MO-Gymnasium environments.

``GatheringGymEnv`` steps the NumPy implementation of the dynamics
(``gathering.numpy_env.GatheringStepper``, tested step for step against the JAX environment):
a vector reward ``(K,)`` with its ``reward_space``, ``render_mode`` ``"rgb_array"`` or
``"ansi"``, seeding through ``reset(seed=...)``. It imports no JAX and holds only NumPy arrays
and Python values, so it pickles, and runs in MO-Gymnasium's ``MOSyncVectorEnv`` and in
``MOAsyncVectorEnv`` workers started with fork or spawn.

``import gpbppo`` registers ``gpbppo/gather-2obj-v0`` and ``gpbppo/gather-3obj-v0`` with this
class as their entry point (``gym_registration``), so ``mo_gymnasium.make(
"gpbppo/gather-2obj-v0")`` works after it, and ``gymnasium.make("gpbppo:gpbppo/gather-2obj-v0")``
anywhere. The environment truncates itself after its horizon (terminates, with
``observe_time``), on the step the registration's ``max_episode_steps`` also ends it.

``obs_format`` lays the observation out for the learner: ``"hwc"`` ``(H, W, C)`` (the JAX
environment's), ``"chw"`` ``(C, H, W)`` (PyTorch convolutions), ``"flat"`` ``(H * W * C,)``
(the ``"hwc"`` observation flattened: MLP learners such as MORL-Baselines' Envelope and PCN).
"""

from __future__ import annotations

import operator
from types import SimpleNamespace

import gymnasium
import numpy as np
from gymnasium import spaces

from gpbppo.choices import check_choice
from gpbppo.envs.gathering.numpy_env import NUM_ACTIONS, GatheringStepper
from gpbppo.envs.gathering.render import render_rgb, render_text
from gpbppo.envs.gym_registration import (  # noqa: F401  (still importable from here)
    NAMESPACE,
    gymnasium_id,
    register_gymnasium_envs,
)

OBS_FORMATS = ("hwc", "chw", "flat")


class GatheringGymEnv(gymnasium.Env):
    """A gathering variant behind the Gymnasium API.

    ``env_id``: a preset id or alias, a registered variant's name, a variant file, a
    ``GatheringSpec``, ``Variant`` or dict of its fields; ``overrides`` replace spec fields.
    Observation in ``{0, 1}`` (the time to go in ``[0, 1]`` with ``observe_time``) float32,
    laid out by ``obs_format``; 8 discrete actions; reward ``(K,)`` float32 (``e_k`` when an
    item of objective ``k`` is collected).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        env_id="gather-2obj",
        render_mode: str | None = None,
        obs_format: str = "hwc",
        **overrides,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        check_choice(obs_format, OBS_FORMATS, "obs_format")
        self.dynamics = GatheringStepper(env_id, **overrides)
        self.env_id = env_id
        self.render_mode = render_mode
        self.obs_format = obs_format
        height, width, channels = self.dynamics.observation_shape
        shape = {
            "hwc": (height, width, channels),
            "chw": (channels, height, width),
            "flat": (height * width * channels,),
        }[obs_format]
        k = self.dynamics.num_objectives
        self.observation_space = spaces.Box(0.0, 1.0, shape, np.float32)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.reward_space = spaces.Box(0.0, 1.0, (k,), np.float32)
        self.reward_dim = k
        self._started = False

    @property
    def gathering_spec(self):
        """The ``GatheringSpec`` this environment steps."""
        return self.dynamics.spec

    def _observation(self) -> np.ndarray:
        obs = self.dynamics.obs  # the live (H, W, C) buffer: always hand out a copy
        if self.obs_format == "chw":
            return obs.transpose(2, 0, 1).copy()
        if self.obs_format == "flat":
            return obs.reshape(-1).copy()
        return obs.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.dynamics.reset(self.np_random)
        self._started = True
        return self._observation(), {}

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        try:
            index = operator.index(action)  # ints, NumPy integers and 0-d integer arrays
        except TypeError:
            index = -1
        if not 0 <= index < NUM_ACTIONS:
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        _, reward, terminated, truncated = self.dynamics.step(index)
        return self._observation(), reward, terminated, truncated, {}

    def render(self):
        if not self._started or self.render_mode is None:
            return None
        state = SimpleNamespace(**self.dynamics.get_state())
        params = SimpleNamespace(walls=self.dynamics.walls, region_map=self.dynamics.region_map)
        if self.render_mode == "ansi":
            return render_text(state, params)
        return render_rgb(state, params)
