"""The one episode runner: what it records, the horizon it runs, termination, key use."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    fixed_action_params,  # noqa: E402
    scene,
)

import gpbppo
from gpbppo.evaluation.episodes import (
    Actor,
    Constant,
    Schedule,
    run_episodes,
    simulate,
    without_truncation,
)
from gpbppo.networks import ActorCritic, init_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO

C_RIGHT = 7


def _everything(env, env_params, step):
    return {
        "t": step.t,
        "action": step.action,
        "reward": step.reward,
        "preference": step.preference,
        "done": step.done,
        "agent": step.next_state.agent_pos,
    }


def _reward_and_done(env, env_params, step):
    return step.reward, step.done


@pytest.fixture(scope="module")
def grid():
    env, params = gpbppo.make("gather-2obj")
    network = ActorCritic(num_actions=8, num_objectives=2)
    net_params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    return env, params, network, net_params


def test_simulate_from_a_drawn_state_follows_the_actor():
    env, params, state = scene("A11.\n....", items_per_objective=2)
    network = ActorCritic(num_actions=8, num_objectives=2)
    net_params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    actor = Actor(network, fixed_action_params(net_params, C_RIGHT), greedy=True)
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    out = simulate(actor, env, params, Constant(jnp.array([0.5, 0.5])), state, keys, _everything)
    np.testing.assert_array_equal(out["action"], [C_RIGHT] * 3)
    np.testing.assert_array_equal(out["t"], [0, 1, 2])
    # two collects step into the items' cells, the third faces the border
    np.testing.assert_array_equal(out["reward"], [[1, 0], [1, 0], [0, 0]])
    np.testing.assert_array_equal(out["agent"], [[0, 1], [0, 2], [0, 2]])


def test_episodes_run_the_horizon_whatever_the_environments_time_limit(grid):
    env, params, network, net_params = grid
    assert int(params.max_steps) == 25
    actor = Actor(network, net_params)
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    episodes = run_episodes(
        actor, env, params, Constant(jnp.array([0.5, 0.5])), keys, 40, _everything
    )
    steps = episodes.steps
    assert steps["reward"].shape == (4, 40, 2) and episodes.initial.items.shape == (4, 8, 8)
    assert not np.asarray(steps["done"]).any()  # truncation is the scan's, not the env's
    np.testing.assert_array_equal(episodes.objective_rewards, np.asarray(steps["reward"]).sum(1))
    assert int(without_truncation(params, 40).max_steps) == 41


def test_rewards_to_last_gain_stop_at_the_last_step_of_positive_scalarised_reward(grid):
    """At [1,0] the items of objective 2 collected after the last item of objective 1 are not
    counted (they are walked into once nothing of value is left); those before it are."""
    env, params, network, net_params = grid
    keys = jax.random.split(jax.random.PRNGKey(6), 64)
    w = jnp.array([1.0, 0.0])
    episodes = run_episodes(
        Actor(network, net_params), env, params, Constant(w), keys, 25, _everything
    )
    rewards = np.asarray(episodes.steps["reward"])  # (E, T, K)
    gains = rewards @ np.asarray(w) > 0  # (E, T)
    last = np.where(gains.any(1), gains.shape[1] - 1 - np.argmax(gains[:, ::-1], 1), -1)
    upto = np.arange(rewards.shape[1])[None] <= last[:, None]  # (E, T)
    expected = (rewards * upto[..., None]).sum(1)
    np.testing.assert_array_equal(episodes.rewards_to_last_gain, expected)
    # the untrained policy walks into items after its last one of value in some episodes
    assert (np.asarray(episodes.objective_rewards)[:, 1] > expected[:, 1]).any()
    assert (expected[:, 0] == np.asarray(episodes.objective_rewards)[:, 0]).all()


def test_summed_rewards_stop_at_termination():
    env, params = gpbppo.make("deep-sea-treasure-v0")
    network = PPO.create(PPOConfig(env_id="deep-sea-treasure-v0")).network
    net_params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    keys = jax.random.split(jax.random.PRNGKey(3), 32)
    episodes = run_episodes(
        Actor(network, net_params),
        env,
        params,
        Constant(jnp.array([0.5, 0.5])),
        keys,
        30,
        _reward_and_done,
    )
    rewards, done = (np.asarray(x) for x in episodes.steps)
    alive = np.cumsum(done, 1) - done == 0  # (E, T), up to and including the ending step
    assert (~alive).any(), "some episode should end before the horizon"
    expected = (rewards * alive[..., None]).sum(1)
    np.testing.assert_allclose(episodes.objective_rewards, expected, rtol=1e-6)


def test_per_episode_preferences_and_schedules(grid):
    env, params, network, net_params = grid
    actor = Actor(network, net_params)
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    prefs = jnp.array([[1.0, 0.0], [0.3, 0.7], [0.0, 1.0]])
    episodes = run_episodes(
        actor, env, params, Constant(prefs), keys, 5, _everything, preference_axis=0
    )
    np.testing.assert_array_equal(episodes.steps["preference"], np.repeat(prefs[:, None], 5, 1))
    schedule = jnp.array([[1.0, 0.0]] * 2 + [[0.0, 1.0]] * 3)
    episodes = run_episodes(actor, env, params, Schedule(schedule), keys, 5, _everything)
    np.testing.assert_array_equal(
        episodes.steps["preference"], np.broadcast_to(schedule, (3, 5, 2))
    )


def test_an_episode_does_not_depend_on_its_batch(grid):
    env, params, network, net_params = grid
    actor = Actor(network, net_params)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    w = Constant(jnp.array([0.4, 0.6]))
    batch = run_episodes(actor, env, params, w, keys, 25, _everything)
    alone = run_episodes(actor, env, params, w, keys[1:2], 25, _everything)
    for name in ("action", "reward", "agent"):
        np.testing.assert_array_equal(batch.steps[name][1:2], alone.steps[name])
    # the episode's key splits into (reset, steps); each step key draws the action
    reset_key, key = jax.random.split(keys[1])
    obs, _ = env.reset(reset_key, params)
    first = jax.random.split(key, 25)[0]
    logits, _ = network.apply(net_params, obs[None], w.preference[None])
    assert int(batch.steps["action"][1, 0]) == int(jax.random.categorical(first, logits[0]))
