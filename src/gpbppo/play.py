"""Play one episode with a policy, for the terminal (text frames) or as an animated GIF."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from PIL import Image

from gpbppo.envs.gathering import ACTION_NAMES, EnvState
from gpbppo.envs.gathering.render import render_rgb, render_text
from gpbppo.policy import Policy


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
        return self.rewards.sum(0)

    @property
    def episode_return(self) -> float:
        return float(self.objective_rewards @ self.preference)


def play_episode(
    policy: Policy, preference, seed: int = 0, greedy: bool = False, horizon: int | None = None
) -> Episode:
    """Play one episode at ``preference`` from the reset drawn by ``seed``."""
    w = np.asarray(policy.check_preference(preference))
    env, params = policy.env, policy.env_params
    horizon = int(params.max_steps) if horizon is None else horizon
    key = jax.random.PRNGKey(seed)
    key, reset_key = jax.random.split(key)
    obs, state = env.reset(reset_key, params)
    step = jax.jit(env.step)
    states, actions, rewards = [state], [], []
    frames = [f"t=0  preference {np.round(w, 3).tolist()}\n" + render_text(state, params)]
    total = np.zeros(env.num_objectives)
    for t in range(horizon):
        key, act_key = jax.random.split(key)
        action = int(policy.act(obs, w, act_key, greedy=greedy))
        obs, state, reward, _, _ = step(act_key, state, jnp.asarray(action), params)
        reward = np.asarray(reward)
        total += reward
        states.append(state)
        actions.append(action)
        rewards.append(reward)
        frames.append(
            f"t={t + 1}  action {ACTION_NAMES[action]:<13} collected "
            f"{' '.join(f'{v:.0f}' for v in total)}\n" + render_text(state, params)
        )
    return Episode(states, actions, np.array(rewards), w, frames, params)


def save_gif(episode: Episode, path: str | Path, cell: int = 32, frame_ms: int = 250) -> Path:
    """Write the episode as an animated GIF (one frame per state)."""
    images = [
        Image.fromarray(render_rgb(state, episode.env_params, cell=cell))
        for state in episode.states
    ]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    return path
