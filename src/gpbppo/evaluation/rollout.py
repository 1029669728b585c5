"""Batched evaluation: the episodes of a preference sweep as one compiled program.

``evaluate`` flattens a sweep's episodes over (preference, episode), splits them into equal
batches of at most ``batch_size`` side by side (vmapped), and runs every batch in one jitted
call (``lax.map`` over the batches): one host transfer in, one out, and one compile per sweep
shape. Each episode's key is fixed by its index in the sweep, so the results are the same for
any batch size and any split of the sweep into blocks (``first_index``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import evaluation_episode_keys
from gpbppo.evaluation.planning import rollout_actor
from gpbppo.policy import Policy
from gpbppo.preferences import SIMPLEX_TOL, scalarize, validate_preference

# episodes side by side per batch: the batch of the quiet-machine figures in
# benchmarks/README.md (``benchmarks/eval_throughput.py --batch-sizes`` times others; on the
# loaded 2-core machine 512-2048 measured within the noise of one another)
DEFAULT_BATCH_SIZE = 1024


@dataclass(frozen=True)
class EpisodeResults:
    """Per-episode outcomes of an evaluation.

    Attributes:
        preferences: ``(P, K)`` the evaluated preferences.
        returns: ``(P, E)`` undiscounted return ``sum_t w . r_t`` of each episode.
        objective_rewards: ``(P, E, K)`` summed reward vector of each episode.
        rewards_to_last_gain: ``(P, E, K)`` the same summed up to each episode's last step of
            positive ``w . r`` (``episodes.Episodes.rewards_to_last_gain``: on the gathering
            grids, the items collected on the way to the last item of value); None where the
            evaluation did not record it (episodes stepped on the host, older files).
    """

    preferences: np.ndarray
    returns: np.ndarray
    objective_rewards: np.ndarray
    rewards_to_last_gain: np.ndarray | None = None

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


def batch_layout(total: int, batch_size: int) -> tuple[int, int]:
    """``(batches, size)``: the fewest batches of at most ``batch_size`` episodes that hold
    ``total``, all of one size (one compiled shape), padded by fewer than ``batches`` episodes.

    Why equal batches: padding the last of ``ceil(total / batch_size)`` full batches wasted
    up to a whole batch (9% of the 10,302-episode ``gather-3obj`` sweep at 1024).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    batches = -(-total // batch_size)
    return batches, -(-total // batches)


@partial(jax.jit, static_argnames=("env", "horizon"))
def _sweep(actor: Actor, env, env_params, keys: jax.Array, preferences: jax.Array, horizon: int):
    """Summed reward vectors ``(2, N, B, K)`` of ``N`` batches of ``B`` episodes, over the
    whole episode and up to its last gain: ``keys (N, B, ...)``, ``preferences (N, B, K)``; the
    batches one after another in one program."""

    def batch(inputs):
        batch_keys, batch_preferences = inputs
        episodes = run_episodes(
            actor,
            env,
            env_params,
            Constant(batch_preferences),
            batch_keys,
            horizon,
            preference_axis=0,
        )
        return jnp.stack([episodes.objective_rewards, episodes.rewards_to_last_gain])

    return jnp.moveaxis(jax.lax.map(batch, (keys, preferences)), 1, 0)


def _validate_preferences(prefs: np.ndarray, num_objectives: int) -> None:
    """``validate_preference`` for every row of ``prefs (P, K)``: one vectorised check, and the
    row-by-row one (which names what is wrong) only when it fails."""
    prefs64 = prefs.astype(np.float64)
    valid = (
        prefs.shape[1] == num_objectives
        and np.isfinite(prefs64).all()
        and (prefs64 >= 0).all()
        and bool((np.abs(prefs64.sum(1) - 1.0) <= SIMPLEX_TOL).all())
    )
    if not valid:
        for w in prefs:
            validate_preference(w, num_objectives)


def evaluate(
    policy: Policy,
    preferences,
    num_episodes: int,
    key: jax.Array,
    horizon: int | None = None,
    greedy: bool = False,
    batch_size: int = DEFAULT_BATCH_SIZE,
    progress: bool = False,
    first_index: int = 0,
    rollout_improvement: bool = False,
) -> EpisodeResults:
    """Run ``num_episodes`` episodes at each preference ``(P, K)``; returns per-episode results.

    Episodes are flattened over (preference, episode) and run in equal batches of at most
    ``batch_size`` (``batch_layout``), all batches in one compiled call (with ``progress``, one
    call per batch, to advance the bar). Episode ``e`` at preference ``p`` uses key
    ``fold_in(key, p * num_episodes + e)`` (``optimum.evaluation_episode_keys``, which also
    gives the optimum of these episodes): results do not depend on ``batch_size``.
    ``first_index``: the index of ``preferences[0]`` in a larger sweep split into blocks, so
    that a block's episodes are that sweep's episodes. ``rollout_improvement``: each action
    chosen by simulating every action followed by the greedy policy to the horizon
    (``planning.RolloutActor``, about ``A T`` times the compute; ``greedy`` has no effect).
    """
    if not policy.env_kind.is_jax:
        raise ValueError(
            f"evaluate runs JAX environments; {policy.env_id} is stepped on the host: use "
            "gpbppo.evaluation.mo.evaluate_front (MORL-Baselines' protocol)"
        )
    prefs = np.atleast_2d(np.asarray(preferences, np.float32))
    _validate_preferences(prefs, policy.num_objectives)
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    horizon = int(policy.env_params.max_steps) if horizon is None else int(horizon)
    total = len(prefs) * num_episodes
    batches, size = batch_layout(total, batch_size)

    # pad to whole batches by repeating the last episode (its outcome is dropped below)
    index = np.minimum(np.arange(batches * size), total - 1)
    episode_keys = evaluation_episode_keys(key, len(prefs), num_episodes, first_index)
    flat_keys = episode_keys.reshape(total, *episode_keys.shape[2:])
    keys = flat_keys[index].reshape(batches, size, *flat_keys.shape[1:])
    batch_prefs = jnp.asarray(prefs[index // num_episodes].reshape(batches, size, -1))

    if rollout_improvement:
        actor = rollout_actor(policy.network, policy.params, horizon)
    else:
        actor = Actor(policy.network, policy.params, greedy)
    sweep = partial(_sweep, actor, policy.env, policy.env_params, horizon=horizon)
    if progress:
        outputs = []
        with tqdm(total=total, unit="ep", desc="evaluate") as bar:
            for i in range(batches):
                outputs.append(np.asarray(sweep(keys[i : i + 1], batch_prefs[i : i + 1])))
                bar.update(min(size, total - i * size))
        out = np.concatenate(outputs, axis=1)
    else:
        out = np.asarray(sweep(keys, batch_prefs))
    rewards, to_gain = (
        o.reshape(batches * size, -1)[:total].reshape(len(prefs), num_episodes, -1) for o in out
    )
    returns = scalarize(rewards, prefs[:, None, :])  # (P, E)
    return EpisodeResults(
        preferences=prefs, returns=returns, objective_rewards=rewards, rewards_to_last_gain=to_gain
    )
