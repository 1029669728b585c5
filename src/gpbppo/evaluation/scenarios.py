"""Preferences that shift inside an episode (docs/spec.md §4.4-4.5), as vmapped JAX programs.

- ``time_shift``: the preference follows a schedule over time steps; standard PPO switches to
  the policy trained for the current preference (policies stacked along a leading axis).
- ``region_shift``: each cell belongs to a region (the environment's ``region_map``) and each
  region has its own preference (scenario data, ``region_preferences (R, K)``: the thesis'
  presets are ``region_preferences(env_id)``); before every action the agent simulates ``M``
  look-ahead rollouts of ``L`` steps with its current policy and preference, counts the regions
  visited at rollout steps ``0..L-1`` and acts under the count-weighted mix of the regions'
  preferences.

Both run through the one episode runner, ``gpbppo.evaluation.episodes``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.gathering import EnvParams, GatheringEnv
from gpbppo.envs.registry import region_preferences_of
from gpbppo.evaluation.episodes import Actor, Constant, Schedule, run_episodes, simulate
from gpbppo.networks import ActorCritic
from gpbppo.preferences import SIMPLEX_TOL, scalarize
from gpbppo.struct import pytree_dataclass, static_field

# the look-ahead lengths L of the thesis' region shift (docs/spec.md §4.5)
LOOKAHEADS = (1, 5, 10, 15)


# ------------------------------------------------------------------------------ time shift
def shift_schedule(
    sequence: np.ndarray, period: int, horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """Preference per step ``(T, K)`` and the index into ``sequence`` ``(T,)``: the
    preference changes every ``period`` steps, staying on the last one if it runs out."""
    sequence = np.asarray(sequence, np.float32)
    index = np.minimum(np.arange(horizon) // period, len(sequence) - 1)
    return sequence[index], index


def draw_sequences(candidates: np.ndarray, length: int, count: int, seed: int) -> np.ndarray:
    """``count`` sequences ``(count, length, K)`` of candidates, consecutive ones distinct."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        seq = [rng.integers(len(candidates))]
        while len(seq) < length:
            choice = rng.integers(len(candidates) - 1)
            seq.append(choice + (choice >= seq[-1]))  # any candidate but the previous one
        out.append(np.asarray(candidates)[seq])
    return np.asarray(out, np.float32)


def _reward_and_action(env, env_params, step):
    return step.reward, step.action


def time_shift_rewards(
    network: ActorCritic,
    params_stack,
    env: GatheringEnv,
    env_params: EnvParams,
    preferences: np.ndarray,
    policy_index: np.ndarray,
    num_episodes: int,
    key: jax.Array,
    greedy: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step reward vectors ``(E, T, K)`` and actions ``(E, T)`` under a preference
    schedule ``(T, K)``.

    At step ``t`` the agent acts with ``params_stack[policy_index[t]]`` (a pytree with a leading
    policy axis; a single GPB policy is a stack of one with index 0) and preference
    ``preferences[t]``. Episodes run ``T`` steps whatever the training horizon was.
    """
    preferences = jnp.asarray(preferences, jnp.float32)
    episodes = run_episodes(
        Actor(network, params_stack, greedy, jnp.asarray(policy_index, jnp.int32)),
        env,
        env_params,
        Schedule(preferences),
        jax.random.split(key, num_episodes),
        preferences.shape[0],
        _reward_and_action,
    )
    rewards, actions = episodes.steps
    return np.asarray(rewards), np.asarray(actions)


# ---------------------------------------------------------------------------- region shift
def region_preferences(env_id: str) -> np.ndarray:
    """The region preferences ``(R, K)`` float32 of a gathering environment: the thesis' for
    the presets (region ``r`` favours objective ``r``, ``envs.gathering.layouts.
    REGION_PREFERENCES``), a variant's from its file (``region_preferences``; uniform for a
    variant with one region); ``ValueError`` for a variant with regions but none given
    (``registry.region_preferences_of``)."""
    return np.asarray(region_preferences_of(env_id), np.float32)


def validate_region_preferences(preferences, region_map, num_objectives: int) -> np.ndarray:
    """``preferences`` as ``(R, K)`` float32, one point of the simplex per region of
    ``region_map (H, W)``; ``ValueError`` saying what is wrong otherwise."""
    num_regions = int(np.asarray(region_map).max()) + 1
    prefs = np.asarray(preferences, np.float32)
    if prefs.shape != (num_regions, num_objectives):
        raise ValueError(
            f"region_preferences has shape {prefs.shape}, expected "
            f"({num_regions}, {num_objectives}): one preference per region"
        )
    bad = ~np.isfinite(prefs).all(1) | (prefs < 0).any(1) | (np.abs(prefs.sum(1) - 1) > SIMPLEX_TOL)
    if bad.any():
        r = int(np.argmax(bad))
        raise ValueError(
            f"region {r} preference {prefs[r].tolist()} is not on the simplex "
            "(entries >= 0 summing to 1)"
        )
    return prefs


@dataclass(frozen=True)
class RegionEpisodes:
    """Outcomes of region-shift episodes (``E`` episodes, ``T`` steps, ``R`` regions).

    Attributes:
        rewards: ``(E, T, K)`` reward vectors.
        region_rewards: ``(E, R, K)`` objective rewards collected inside each region.
        initial_items: ``(E, R, K)`` items present in each region at reset.
        returns: ``(E,)`` sum over steps of ``w_region(collected cell) . r_t``.
        transitions: ``(E,)`` moves of the agent from one region into another.
        preferences: ``(E, T, K)`` the preference the agent acted under at every step.
    """

    rewards: np.ndarray
    region_rewards: np.ndarray
    initial_items: np.ndarray
    returns: np.ndarray
    transitions: np.ndarray
    preferences: np.ndarray

    def distinct_preferences(self, decimals: int = 6) -> int:
        """Number of distinct preferences used over all episodes."""
        flat = np.round(self.preferences.reshape(-1, self.preferences.shape[-1]), decimals)
        return int(len(np.unique(flat, axis=0)))

    def collection_ratio(self) -> np.ndarray:
        """``(R, K)`` items collected in a region over items initially there (all episodes)."""
        present = self.initial_items.sum(0)
        return np.where(present > 0, self.region_rewards.sum(0) / np.maximum(present, 1), np.nan)


def _region_before(env, env_params, step):
    return env.region_of(step.state, env_params)


def lookahead_preference(
    network: ActorCritic,
    params,
    env: GatheringEnv,
    env_params: EnvParams,
    region_preferences: jax.Array,
    state,
    preference: jax.Array,
    key: jax.Array,
    num_rollouts: int,
    length: int,
) -> jax.Array:
    """The count-weighted mix of ``region_preferences (R, K)`` over ``num_rollouts`` simulated
    rollouts of ``length`` steps from ``state`` (regions counted at rollout steps
    ``0..length-1``), acting sampled at ``preference (K,)``.

    With ``length=1`` this is the preference of the agent's own region. ``(K,)``.
    """
    num_regions = region_preferences.shape[0]
    actor = Actor(network, params, greedy=False)

    def rollout(key):
        if length == 1:  # nothing to simulate: the region the agent stands in
            return env.region_of(state, env_params)[None]
        keys = jax.random.split(key, length)
        return simulate(actor, env, env_params, Constant(preference), state, keys, _region_before)

    regions = jax.vmap(rollout)(jax.random.split(key, num_rollouts))  # (M, L)
    counts = jax.nn.one_hot(regions.reshape(-1), num_regions).sum(0)  # (R,)
    return region_mix(counts, region_preferences)


def region_mix(counts: jax.Array, region_preferences: jax.Array) -> jax.Array:
    """The look-ahead's preference: the mean of ``region_preferences (R, K)`` weighted by the
    visits ``counts (R,)`` the rollouts made to each region -> ``(K,)`` (the thesis' figure 5.4:
    14 visits to a [1,0] region and 11 to a [0,1] one give [0.56, 0.44])."""
    return counts @ region_preferences / counts.sum()


@pytree_dataclass
class Lookahead:
    """The region shift's preference source: before each action, ``lookahead_preference`` from
    the current state, simulating at the preference of the step before (``start`` at step 0).

    Attributes:
        region_preferences: ``(R, K)`` float32.
        start: ``(K,)`` float32, the preference before the first step.
        num_rollouts: ``M`` (static).
        length: ``L`` (static).
    """

    region_preferences: jax.Array
    start: jax.Array
    num_rollouts: int = static_field()
    length: int = static_field()
    uses_key: ClassVar[bool] = True

    def initial(self) -> jax.Array:
        return self.start

    def __call__(self, t, state, previous, key, actor, env, env_params) -> jax.Array:
        return lookahead_preference(
            actor.network,
            actor.params,
            env,
            env_params,
            self.region_preferences,
            state,
            previous,
            key,
            self.num_rollouts,
            self.length,
        )


def _region_step(env, env_params, step):
    return {
        "reward": step.reward,
        "preference": step.preference,
        "region": env.region_of(step.next_state, env_params),  # a collect enters the item's cell
        "previous_region": env.region_of(step.state, env_params),
    }


def region_shift_episodes(
    network: ActorCritic,
    params,
    env: GatheringEnv,
    env_params: EnvParams,
    region_preferences,
    start_preference: np.ndarray,
    horizon: int,
    num_rollouts: int,
    length: int,
    num_episodes: int,
    key: jax.Array,
    greedy: bool = False,
) -> RegionEpisodes:
    """Run region-shift episodes with ``M = num_rollouts`` look-ahead rollouts of ``L = length``
    over the regions of ``env_params.region_map`` with ``region_preferences (R, K)``."""
    if length < 1 or num_rollouts < 1:
        raise ValueError(f"look-ahead needs L >= 1 and M >= 1, got L={length}, M={num_rollouts}")
    region_prefs = validate_region_preferences(
        region_preferences, env_params.region_map, env.num_objectives
    )
    source = Lookahead(
        jnp.asarray(region_prefs),
        jnp.asarray(start_preference, jnp.float32),
        num_rollouts,
        length,
    )
    episodes = run_episodes(
        Actor(network, params, greedy),
        env,
        env_params,
        source,
        jax.random.split(key, num_episodes),
        horizon,
        _region_step,
    )
    steps = jax.device_get(episodes.steps)
    rewards = np.asarray(steps["reward"])  # (E, T, K)
    region = np.asarray(steps["region"])  # (E, T)
    region_onehot = np.eye(len(region_prefs), dtype=np.float32)[region]  # (E, T, R)
    # the return weights each item by the preference of the region where it was collected
    weighted = scalarize(rewards, region_prefs[region])  # (E, T)
    map_onehot = np.eye(len(region_prefs), dtype=np.float32)[np.asarray(env_params.region_map)]
    kinds = np.arange(1, env.num_objectives + 1)
    items = np.asarray(episodes.initial.items)[..., None] == kinds  # (E, H, W, K)
    return RegionEpisodes(
        rewards=rewards,
        region_rewards=(region_onehot[..., None] * rewards[..., None, :]).sum(1),
        initial_items=np.einsum("hwr,ehwk->erk", map_onehot, items.astype(np.float32)),
        returns=weighted.sum(1),
        transitions=(region != np.asarray(steps["previous_region"])).astype(np.int32).sum(1),
        preferences=np.asarray(steps["preference"]),
    )
