"""Rollout improvement (``evaluation.planning``): the action it takes is the best of every
action followed by the greedy policy to the horizon, so on the deterministic grids no episode
returns less than greedy play of the same layout."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_NET

from gpbppo.evaluation.episodes import act
from gpbppo.evaluation.optimum import evaluation_reset_keys, reset_states
from gpbppo.evaluation.planning import RolloutActor, rollout_actor
from gpbppo.evaluation.rollout import evaluate
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.preferences import scalarize

PREFERENCES = [[1.0, 0.0], [0.7, 0.3]]


@pytest.fixture(scope="module")
def policy():
    """An untrained policy that observes time, its no-op actions masked: its greedy play keeps
    moving and collects about one item an episode, so what follows an action depends on how
    many steps are left, and one step of improvement has much to win."""
    config = PPOConfig(observe_time=True, mask_no_ops=True, **SMALL_NET).validate()
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(1), ppo.env.observation_shape)
    return policy_from_params(config, params, env=ppo.env, env_params=ppo.env_params)


def test_no_episode_returns_less_than_greedy_play_of_its_layout(policy):
    key = jax.random.PRNGKey(0)
    greedy = evaluate(policy, PREFERENCES, 24, key, greedy=True).returns
    improved = evaluate(policy, PREFERENCES, 24, key, rollout_improvement=True).returns
    assert improved.shape == greedy.shape == (2, 24)
    assert np.all(improved >= greedy - 1e-5), improved - greedy
    assert improved.mean() > greedy.mean() + 1.0, (improved.mean(), greedy.mean())


@pytest.fixture(scope="module")
def greedy_step(policy):
    """One greedy step on the host, jitted: ``(state, preference) -> (state, w . r)``."""
    env, params = policy.env, policy.env_params

    @jax.jit
    def step(state, preference):
        obs = env.observe(state, params)
        action = act(policy.network, policy.params, obs, preference, None, greedy=True)
        _, state, reward, _, _ = env.step(None, state, action, params)
        return state, scalarize(reward, preference)

    return step


@pytest.mark.parametrize("t", [0, 22])
def test_the_action_taken_is_the_best_of_every_action_then_greedy_play(policy, greedy_step, t):
    """At step ``t`` of a 25-step episode each action is followed by ``24 - t`` greedy steps,
    computed here step by step; the actor takes the best (the greedy action where it ties)."""
    env, params = policy.env, policy.env_params
    horizon = int(params.max_steps)
    preference = jnp.asarray([0.7, 0.3])
    keys = evaluation_reset_keys(jax.random.PRNGKey(5), 1, 6)[0]
    actor = jax.jit(
        lambda obs, state: rollout_actor(policy.network, policy.params, horizon)(
            t, obs, preference, jax.random.PRNGKey(0), state, env, params
        )
    )
    chosen_differs = 0
    for reset_key in keys:
        state = reset_states(env, params, reset_key[None])
        state = jax.tree.map(lambda leaf: jnp.asarray(leaf[0]), state)
        state = state.replace(time=jnp.asarray(t, jnp.int32))
        obs = env.observe(state, params)
        values = []
        for action in range(env.num_actions):
            _, next_state, reward, _, _ = env.step(None, state, action, params)
            total = float(scalarize(reward, preference))
            for _ in range(horizon - 1 - t):  # greedy play to the horizon, step by step
                next_state, gain = greedy_step(next_state, preference)
                total += float(gain)
            values.append(total)
        logits, _ = policy.network.apply(policy.params, obs[None], preference[None])
        base = int(jnp.argmax(logits[0]))
        allowed = [a for a in range(env.num_actions) if logits[0, a] > -1e8]  # not masked
        best = max(values[a] for a in allowed)
        chosen = int(actor(obs, state))
        assert chosen in allowed and values[chosen] == pytest.approx(best, abs=1e-5)
        if values[base] >= best - 1e-5:
            assert chosen == base
        chosen_differs += chosen != base
    if t == 0:  # an untrained policy's first greedy action is not the best in every layout
        assert chosen_differs > 0


def test_one_step_horizon_takes_the_best_immediate_reward(policy):
    key = jax.random.PRNGKey(1)
    improved = evaluate(policy, [[1.0, 0.0]], 16, key, horizon=1, rollout_improvement=True)
    states = reset_states(policy.env, policy.env_params, evaluation_reset_keys(key, 1, 16)[0])
    best = []
    for e in range(16):
        state = jax.tree.map(lambda leaf, e=e: jnp.asarray(leaf[e]), states)
        rewards = [
            float(policy.env.step(None, state, a, policy.env_params)[2][0])
            for a in range(policy.env.num_actions)
        ]
        best.append(max(rewards))
    np.testing.assert_allclose(improved.returns[0], best)


def test_refusals(policy):
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        rollout_actor(policy.network, policy.params, 0)
    actor = RolloutActor(rollout_actor(policy.network, policy.params, 5).base, 5)
    obs = jnp.zeros(policy.env.observation_shape)
    with pytest.raises(ValueError, match="needs the state and the environment"):
        actor(0, obs, jnp.asarray([0.5, 0.5]), jax.random.PRNGKey(0))

    class Gaussian:
        gaussian = object()

    with pytest.raises(ValueError, match="discrete actions"):
        rollout_actor(Gaussian(), {}, 5)
