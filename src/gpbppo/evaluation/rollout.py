"""Batched evaluation: episodes vmapped over preferences x episodes in one compiled program."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import evaluation_episode_keys
from gpbppo.policy import Policy
from gpbppo.preferences import scalarize, validate_preference


@dataclass(frozen=True)
class EpisodeResults:
    """Per-episode outcomes of an evaluation.

    Attributes:
        preferences: ``(P, K)`` the evaluated preferences.
        returns: ``(P, E)`` undiscounted return ``sum_t w . r_t`` of each episode.
        objective_rewards: ``(P, E, K)`` summed reward vector of each episode.
    """

    preferences: np.ndarray
    returns: np.ndarray
    objective_rewards: np.ndarray

    def summary(self) -> list[dict]:
        """Mean and std of the return and of each objective's reward, per preference."""
        rows = []
        for i, w in enumerate(self.preferences):
            rows.append(
                {
                    "preference": [round(float(v), 6) for v in w],
                    "episodes": int(self.returns.shape[1]),
                    "return_mean": float(self.returns[i].mean()),
                    "return_std": float(self.returns[i].std()),
                    "objective_means": [float(v) for v in self.objective_rewards[i].mean(0)],
                    "objective_stds": [float(v) for v in self.objective_rewards[i].std(0)],
                }
            )
        return rows


def evaluate(
    policy: Policy,
    preferences,
    num_episodes: int,
    key: jax.Array,
    horizon: int | None = None,
    greedy: bool = False,
    batch_size: int = 1024,
    progress: bool = False,
    first_index: int = 0,
) -> EpisodeResults:
    """Run ``num_episodes`` episodes at each preference ``(P, K)``; returns per-episode results.

    Episodes are flattened over (preference, episode) and evaluated ``batch_size`` at a time
    (one compiled, vmapped program per batch shape), so memory stays bounded for large grids.
    Episode ``e`` at preference ``p`` uses key ``fold_in(key, p * num_episodes + e)``
    (``optimum.evaluation_episode_keys``, which also gives the optimum of these episodes):
    results do not depend on ``batch_size``. ``first_index``: the index of ``preferences[0]``
    in a larger sweep split into blocks, so that a block's episodes are that sweep's episodes.
    """
    if not policy.env_kind.is_jax:
        raise ValueError(
            f"evaluate runs JAX environments; {policy.env_id} is stepped on the host: use "
            "gpbppo.evaluation.mo.evaluate_front (MORL-Baselines' protocol)"
        )
    prefs = np.atleast_2d(np.asarray(preferences, np.float32))
    for w in prefs:
        validate_preference(w, policy.num_objectives)
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    horizon = int(policy.env_params.max_steps) if horizon is None else int(horizon)
    total = len(prefs) * num_episodes

    actor = Actor(policy.network, policy.params, greedy)

    def run(keys, preferences):
        episodes = run_episodes(
            actor,
            policy.env,
            policy.env_params,
            Constant(preferences),
            keys,
            horizon,
            preference_axis=0,
        )
        return episodes.objective_rewards

    flat_prefs = np.repeat(prefs, num_episodes, axis=0)
    episode_keys = evaluation_episode_keys(key, len(prefs), num_episodes, first_index)
    flat_keys = episode_keys.reshape(total, *episode_keys.shape[2:])
    batch_size = min(batch_size, total)
    outputs = []
    with tqdm(total=total, unit="ep", disable=not progress, desc="evaluate") as bar:
        for start in range(0, total, batch_size):
            stop = min(start + batch_size, total)
            index = np.arange(start, start + batch_size)  # pad to one shape: one compile
            index = np.minimum(index, total - 1)
            out = run(flat_keys[index], jnp.asarray(flat_prefs[index]))
            outputs.append(np.asarray(out)[: stop - start])
            bar.update(stop - start)
    rewards = np.concatenate(outputs).reshape(len(prefs), num_episodes, -1)
    returns = scalarize(rewards, prefs[:, None, :])  # (P, E)
    return EpisodeResults(preferences=prefs, returns=returns, objective_rewards=rewards)
