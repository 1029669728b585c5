"""Preferences that shift inside an episode (SPEC §4.4-4.5), as vmapped JAX programs.

- ``time_shift``: the preference follows a schedule over time steps; standard PPO switches to
  the policy trained for the current preference (policies stacked along a leading axis).
- ``region_shift``: each cell belongs to a region with its own preference; before every action
  the agent simulates ``M`` look-ahead rollouts of ``L`` steps with its current policy and
  preference, counts the regions visited at rollout steps ``0..L-1`` and acts under the
  count-weighted mix of the regions' preferences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.gathering import EnvParams, GatheringEnv
from gpbppo.networks import ActorCritic


def act(network: ActorCritic, params, obs, preference, key, greedy: bool) -> jax.Array:
    """One action for one observation ``(H, W, C)`` at ``preference (K,)``: sampled, or the
    most likely with ``greedy``."""
    logits, _ = network.apply(params, obs[None], preference[None])
    if greedy:
        return jnp.argmax(logits[0])
    return jax.random.categorical(key, logits[0])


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


@partial(jax.jit, static_argnames=("network", "env", "greedy"))
def _time_shift_batch(network, env, greedy, params_stack, env_params, prefs, index, keys):
    """Rewards ``(E, T, K)`` and actions ``(E, T)``; compiled once per architecture and shape."""
    horizon = prefs.shape[0]
    env_params = env_params.replace(max_steps=jnp.asarray(horizon + 1, jnp.int32))

    def episode(key):
        reset_key, key = jax.random.split(key)
        obs, state = env.reset(reset_key, env_params)

        def step(carry, inputs):
            obs, state = carry
            w, i, step_key = inputs
            params = jax.tree.map(lambda p: p[i], params_stack)
            action = act(network, params, obs, w, step_key, greedy)
            obs, state, reward, _, _ = env.step(step_key, state, action, env_params)
            return (obs, state), (reward, action)

        keys = jax.random.split(key, horizon)
        _, (rewards, actions) = jax.lax.scan(step, (obs, state), (prefs, index, keys))
        return rewards, actions

    return jax.vmap(episode)(keys)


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
    rewards, actions = _time_shift_batch(
        network,
        env,
        greedy,
        params_stack,
        env_params,
        jnp.asarray(preferences, jnp.float32),
        jnp.asarray(policy_index, jnp.int32),
        jax.random.split(key, num_episodes),
    )
    return np.asarray(rewards), np.asarray(actions)


# ---------------------------------------------------------------------------- region shift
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


def lookahead_preference(
    network: ActorCritic,
    params,
    env: GatheringEnv,
    env_params: EnvParams,
    state,
    preference: jax.Array,
    key: jax.Array,
    num_rollouts: int,
    length: int,
) -> jax.Array:
    """The count-weighted mix of region preferences over ``num_rollouts`` simulated rollouts
    of ``length`` steps from ``state`` (regions counted at rollout steps ``0..length-1``).

    With ``length=1`` this is the preference of the agent's own region. ``(K,)``.
    """
    num_regions = env_params.region_preferences.shape[0]

    def rollout(key):
        def sim_step(carry, step_key):
            state = carry
            region = env.region_of(state, env_params)
            obs = env.observe(state, env_params)
            action = act(network, params, obs, preference, step_key, greedy=False)
            _, state, _, _, _ = env.step(step_key, state, action, env_params)
            return state, region

        if length == 1:  # nothing to simulate: the region the agent stands in
            return env.region_of(state, env_params)[None]
        _, regions = jax.lax.scan(sim_step, state, jax.random.split(key, length))
        return regions  # (length,)

    regions = jax.vmap(rollout)(jax.random.split(key, num_rollouts))  # (M, L)
    counts = jax.nn.one_hot(regions.reshape(-1), num_regions).sum(0)  # (R,)
    return counts @ env_params.region_preferences / counts.sum()


def region_shift_episodes(
    network: ActorCritic,
    params,
    env: GatheringEnv,
    env_params: EnvParams,
    start_preference: np.ndarray,
    horizon: int,
    num_rollouts: int,
    length: int,
    num_episodes: int,
    key: jax.Array,
    greedy: bool = False,
) -> RegionEpisodes:
    """Run region-shift episodes with ``M = num_rollouts`` look-ahead rollouts of ``L = length``."""
    if length < 1 or num_rollouts < 1:
        raise ValueError(f"look-ahead needs L >= 1 and M >= 1, got L={length}, M={num_rollouts}")
    env_params = env_params.replace(max_steps=jnp.asarray(horizon + 1, jnp.int32))
    num_regions = env_params.region_preferences.shape[0]
    kinds = jnp.arange(1, env.num_objectives + 1)

    def episode(key):
        reset_key, key = jax.random.split(key)
        obs, state = env.reset(reset_key, env_params)
        region_onehot = jax.nn.one_hot(env_params.region_map, num_regions)  # (H, W, R)
        item_onehot = (state.items[..., None] == kinds).astype(jnp.float32)  # (H, W, K)
        initial = jnp.einsum("hwr,hwk->rk", region_onehot, item_onehot)

        def step(carry, step_key):
            state, preference = carry
            look_key, act_key = jax.random.split(step_key)
            preference = lookahead_preference(
                network,
                params,
                env,
                env_params,
                state,
                preference,
                look_key,
                num_rollouts,
                length,
            )
            obs = env.observe(state, env_params)
            action = act(network, params, obs, preference, act_key, greedy)
            old_region = env.region_of(state, env_params)
            _, state, reward, _, _ = env.step(act_key, state, action, env_params)
            region = env.region_of(state, env_params)  # a collect steps into the item's cell
            weight = env_params.region_preferences[region]
            out = {
                "reward": reward,
                "region_reward": jax.nn.one_hot(region, num_regions)[:, None] * reward,
                "return": weight @ reward,
                "transition": (region != old_region).astype(jnp.int32),
                "preference": preference,
            }
            return (state, preference), out

        start = jnp.asarray(start_preference, jnp.float32)
        _, out = jax.lax.scan(step, (state, start), jax.random.split(key, horizon))
        return out, initial

    out, initial = jax.jit(jax.vmap(episode))(jax.random.split(key, num_episodes))
    out = jax.device_get(out)
    return RegionEpisodes(
        rewards=np.asarray(out["reward"]),
        region_rewards=np.asarray(out["region_reward"]).sum(1),
        initial_items=np.asarray(initial),
        returns=np.asarray(out["return"]).sum(1),
        transitions=np.asarray(out["transition"]).sum(1),
        preferences=np.asarray(out["preference"]),
    )
