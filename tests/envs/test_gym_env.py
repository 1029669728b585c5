"""The gathering environments through Gymnasium and MO-Gymnasium."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
mo_gym = pytest.importorskip("mo_gymnasium")

import jax  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import gpbppo  # noqa: E402, F401  (registers the gpbppo/ ids)
from gpbppo.envs.gym_env import GatheringGymEnv  # noqa: E402

IDS = ["gpbppo/gather-2obj-v0", "gpbppo/gather-3obj-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_mo_gymnasium_make_and_spaces(env_id):
    env = mo_gym.make(env_id)
    k = 2 if "2obj" in env_id else 3
    assert env.unwrapped.reward_space.shape == (k,) and env.unwrapped.reward_dim == k
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info == {}
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert reward.shape == (k,) and reward.dtype == np.float32
    assert env.unwrapped.reward_space.contains(reward)
    assert not terminated and not truncated


@pytest.mark.parametrize("env_id", IDS)
def test_passes_gymnasiums_checker_through_linear_reward(env_id):
    """As MO-Gymnasium checks its own environments: scalarised by LinearReward."""
    env = mo_gym.make(env_id, disable_env_checker=True)
    k = env.unwrapped.reward_dim
    check_env(mo_gym.wrappers.LinearReward(env, weight=np.ones(k) / k), skip_render_check=True)


def test_seeding_and_dynamics_match_the_jax_environment():
    env = GatheringGymEnv("gather-2obj")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # replay the same actions through the JAX environment from the same state
    obs, _ = env.reset(seed=3)
    state = env._state
    rng = np.random.default_rng(0)
    total = np.zeros(2)
    for t in range(25):
        action = int(rng.integers(8))
        obs, reward, terminated, truncated, _ = env.step(action)
        ref_obs, state, ref_reward, _, ref_trunc = env.jax_env.step(
            jax.random.PRNGKey(0), state, action, env.jax_params
        )
        np.testing.assert_array_equal(obs, np.asarray(ref_obs))
        np.testing.assert_array_equal(reward, np.asarray(ref_reward))
        assert truncated == bool(ref_trunc) == (t == 24)
        total += reward
    assert total.sum() <= 12


def test_render_modes_and_errors():
    env = GatheringGymEnv("gather-2obj", render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert "A" in text and len(text.splitlines()) == 8
    rgb = GatheringGymEnv("gather-3obj", render_mode="rgb_array")
    rgb.reset(seed=0)
    assert rgb.render().shape == (240, 240, 3)
    with pytest.raises(ValueError, match="render_mode"):
        GatheringGymEnv(render_mode="human")
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(9)
    with pytest.raises(RuntimeError, match="reset"):
        GatheringGymEnv().step(0)
