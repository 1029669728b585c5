"""The host episode loop (``run_host_episodes``) and a JAX environment stepped from the host."""

import jax
import numpy as np
import pytest

from gpbppo.evaluation.host_episodes import JaxHostEnv, run_host_episodes
from gpbppo.play import play_episode
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO


class ScriptedEnv:
    """Copy ``i``'s episodes last ``lengths[i]`` steps (then it restarts on the same step);
    every step's reward is ``[action, 1]``."""

    def __init__(self, lengths):
        self.lengths = np.asarray(lengths)
        self.seeds, self.steps = [], 0

    def reset(self, *, seed=None):
        self.seeds.append(seed)
        self.t = np.zeros(len(self.lengths), int)
        return self.t.copy(), {}

    def step(self, actions):
        self.steps += 1
        self.t += 1
        reward = np.stack([np.asarray(actions, float), np.ones(len(self.lengths))], -1)
        ended = self.t % self.lengths == 0
        return self.t.copy(), reward, ended, np.zeros_like(ended), {}


def test_host_episodes_count_each_copy_until_its_end_and_discount():
    env = ScriptedEnv([2, 3])
    preferences = np.array([[0.3, 0.7], [1.0, 0.0]])

    def act(obs, w):  # the action carries the preference into the reward
        assert obs.shape == (2,) and w is not None
        return np.round(10 * w[:, 0])

    out = run_host_episodes(env, act, preferences, episodes=2, gamma=0.5, seed=7)
    # copy 0: actions 3 for 2 steps (its third step is the next episode's, not counted)
    np.testing.assert_allclose(out.objective_returns, [[6.0, 2.0], [30.0, 3.0]])
    np.testing.assert_allclose(
        out.discounted_objective_returns, [[3 + 1.5, 1 + 0.5], [10 + 5 + 2.5, 1 + 0.5 + 0.25]]
    )
    assert env.seeds == [7, None]  # every round from a reset, the first one seeded
    assert env.steps == 2 * 3  # a round lasts until the longest episode ends


@pytest.fixture(scope="module")
def gathering_policy():
    config = PPOConfig(env_id="gather-2obj", num_envs=4, num_steps=8, num_minibatches=2)
    return policy_from_params(config, PPO.create(config).init(jax.random.PRNGKey(1)).params)


def test_jax_host_env_keeps_one_key_chain_and_truncates_at_the_horizon(gathering_policy):
    policy = gathering_policy
    env = JaxHostEnv(policy.env, policy.env_params, horizon=3)
    obs, _ = env.reset(seed=4)
    key, reset_key = jax.random.split(jax.random.PRNGKey(4))
    expected_obs, state = policy.env.reset(reset_key, policy.env_params)
    np.testing.assert_array_equal(obs[0], expected_obs)
    for t in range(3):
        key, step_key = jax.random.split(key)
        np.testing.assert_array_equal(env.step_key, step_key)
        _, reward, terminated, truncated, _ = env.step(np.array([4 + t % 4]))
        assert reward.shape == (1, 2) and not terminated[0] and truncated[0] == (t == 2)
    assert len(env.states) == 4 and env.actions == [4, 5, 6]


def test_play_episode_runs_the_horizon_and_is_reproducible(gathering_policy):
    a = play_episode(gathering_policy, [0.7, 0.3], seed=2, horizon=30)  # past the time limit
    assert len(a.actions) == 30 and len(a.states) == 31 and len(a.text_frames) == 31
    assert a.text_frames[0].startswith("t=0  preference [0.7,0.3]\n")
    np.testing.assert_array_equal(a.objective_rewards, a.rewards.sum(0))
    assert a.episode_return == pytest.approx(float(a.objective_rewards @ [0.7, 0.3]))
    b = play_episode(gathering_policy, [0.7, 0.3], seed=2, horizon=30)
    assert a.actions == b.actions and np.array_equal(a.rewards, b.rewards)
    with pytest.raises(ValueError, match="horizon"):
        play_episode(gathering_policy, [0.7, 0.3], horizon=0)
