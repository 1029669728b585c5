"""Play one episode with a policy, for the terminal (text frames) or as an animated GIF."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from gpbppo.envs.gathering import ACTION_NAMES, EnvState
from gpbppo.envs.gathering.render import render_rgb, render_text
from gpbppo.evaluation.host_episodes import JaxHostEnv, run_host_episodes
from gpbppo.files import atomic_write_bytes
from gpbppo.policy import Policy
from gpbppo.preferences import format_preference, scalarize


@dataclass(frozen=True)
class Episode:
    """A played episode: states ``T + 1``, actions and reward vectors ``T``."""

    states: list[EnvState]
    actions: list[int]
    rewards: np.ndarray  # (T, K)
    preference: np.ndarray  # (K,)
    text_frames: list[str]
    env_params: object

    @property
    def objective_rewards(self) -> np.ndarray:
        """``(K,)`` the summed reward vector."""
        return self.rewards.sum(0)

    @property
    def episode_return(self) -> float:
        """The scalarised return ``w . sum_t r_t``."""
        return float(scalarize(self.objective_rewards, self.preference))


def play_episode(
    policy: Policy, preference, seed: int = 0, greedy: bool = False, horizon: int | None = None
) -> Episode:
    """Play one episode at ``preference`` from the reset drawn by ``seed``, ``horizon`` steps
    (default: the environment's time limit), one host step at a time."""
    w = np.asarray(policy.check_preference(preference))
    params = policy.env_params
    horizon = int(params.max_steps) if horizon is None else int(horizon)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    env = JaxHostEnv(policy.env, params, horizon)

    def act(obs, _preferences):  # the action is drawn with the step's own key, as always
        return np.array([int(policy.act(obs[0], w, env.step_key, greedy=greedy))])

    run_host_episodes(env, act, w[None], seed=seed)
    frames = [f"t=0  preference {format_preference(w)}\n" + render_text(env.states[0], params)]
    collected = np.cumsum(np.asarray(env.rewards, np.float64), 0)  # (T, K)
    for t, (action, state) in enumerate(zip(env.actions, env.states[1:], strict=True)):
        frames.append(
            f"t={t + 1}  action {ACTION_NAMES[action]:<13} collected "
            f"{' '.join(f'{v:.0f}' for v in collected[t])}\n" + render_text(state, params)
        )
    return Episode(env.states, env.actions, np.array(env.rewards), w, frames, params)


def save_gif(episode: Episode, path: str | Path, cell: int = 32, frame_ms: int = 250) -> Path:
    """Write the episode as an animated GIF (one frame per state)."""
    images = [
        Image.fromarray(render_rgb(state, episode.env_params, cell=cell))
        for state in episode.states
    ]
    return atomic_write_bytes(
        Path(path),
        lambda handle: images[0].save(
            handle, format="GIF", save_all=True, append_images=images[1:], duration=frame_ms, loop=0
        ),
    )
