"""The gathering environments through Gymnasium and MO-Gymnasium: the registration, the NumPy
face against the JAX dynamics, observation formats, pickling and vector environments."""

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
mo_gym = pytest.importorskip("mo_gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import gpbppo  # noqa: E402  (registers the gpbppo/ ids)
from gpbppo.envs.gathering import EnvState, GatheringSpec  # noqa: E402
from gpbppo.envs.gym_env import GatheringGymEnv  # noqa: E402

IDS = ["gpbppo/gather-2obj-v0", "gpbppo/gather-3obj-v0"]
WALLED = GatheringSpec(
    6, 7, 3, 2, 12, walls=(".......", ".##.#..", "....#..", "#......", "..##...", "......#")
)


@pytest.mark.parametrize("env_id", IDS)
def test_mo_gymnasium_make_and_spaces(env_id):
    env = mo_gym.make(env_id)
    k = 2 if "2obj" in env_id else 3
    assert env.unwrapped.reward_space.shape == (k,) and env.unwrapped.reward_dim == k
    assert env.spec.max_episode_steps == (25 if k == 2 else 40)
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


def test_module_id_form_and_no_jax_in_a_fresh_process():
    """``gymnasium.make("gpbppo:...")`` imports gpbppo itself; the face imports no JAX."""
    code = """
import json, sys
import gymnasium
env = gymnasium.make("gpbppo:gpbppo/gather-3obj-v0", obs_format="flat")
obs, _ = env.reset(seed=0)
steps = 0
while True:
    steps += 1
    _, _, terminated, truncated, _ = env.step(0)
    if terminated or truncated:
        break
print(json.dumps({"shape": obs.shape, "steps": steps, "jax": "jax" in sys.modules,
                  "limit": env.spec.max_episode_steps}))
"""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out == {"shape": [10 * 10 * 5], "steps": 40, "jax": False, "limit": 40}
    assert gymnasium.register_envs(gpbppo) is None  # Gymnasium 1.x's way to name the plugin


def test_seeding_and_whole_episodes_match_the_jax_environment():
    env = GatheringGymEnv(WALLED)
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    jax_env, params = gpbppo.make(WALLED)
    step = jax.jit(jax_env.step)
    rng = np.random.default_rng(0)
    for episode in range(3):
        obs, _ = env.reset(seed=episode)
        s = env.dynamics.get_state()
        state = EnvState(*(jnp.asarray(s[k]) for k in ("agent_pos", "items", "time")))
        np.testing.assert_array_equal(obs, np.asarray(jax_env.observe(state, params)))
        for t in range(WALLED.max_steps):
            action = int(rng.integers(8))
            obs, reward, terminated, truncated, _ = env.step(action)
            ref_obs, state, ref_reward, ref_term, ref_trunc = step(
                jax.random.PRNGKey(0), state, action, params
            )
            np.testing.assert_array_equal(obs, np.asarray(ref_obs))
            np.testing.assert_array_equal(reward, np.asarray(ref_reward))
            assert not terminated and not ref_term
            assert truncated == bool(ref_trunc) == (t == WALLED.max_steps - 1)


def test_observation_formats_hold_the_same_layers():
    envs = {f: GatheringGymEnv("gather-2obj", obs_format=f) for f in ("hwc", "chw", "flat")}
    obs = {f: env.reset(seed=5)[0] for f, env in envs.items()}
    for _ in range(10):
        for f, env in envs.items():
            obs[f] = env.step(6)[0]
            assert env.observation_space.contains(obs[f])
    assert obs["hwc"].shape == (8, 8, 4) and obs["chw"].shape == (4, 8, 8)
    np.testing.assert_array_equal(obs["chw"], obs["hwc"].transpose(2, 0, 1))
    np.testing.assert_array_equal(obs["flat"], obs["hwc"].reshape(-1))
    timed = GatheringGymEnv("gather-2obj", obs_format="chw", observe_time=True)
    first, _ = timed.reset(seed=0)
    assert first.shape == (5, 8, 8) and (first[-1] == 1).all()
    with pytest.raises(ValueError, match="obs_format must be one of hwc, chw, flat"):
        GatheringGymEnv(obs_format="nhwc")


def test_returned_observations_are_not_overwritten_by_later_steps():
    env = GatheringGymEnv("gather-2obj")
    first, _ = env.reset(seed=0)
    kept = first.copy()
    for action in range(8):
        env.step(action)
    np.testing.assert_array_equal(first, kept)


def test_pickles_mid_episode_and_continues_identically():
    env = mo_gym.make("gpbppo/gather-2obj-v0")
    env.reset(seed=3)
    for action in (3, 1, 7):
        env.step(action)
    twin = pickle.loads(pickle.dumps(env))
    for action in (0, 5, 2, 6, 4):
        a, b = env.step(action), twin.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(env.reset(seed=9)[0], twin.reset(seed=9)[0])


def _vector_rollout(vector_env, steps: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = vector_env.reset(seed=[0, 1, 2])
    observations, rewards = [obs], []
    actions = np.random.default_rng(0).integers(0, 8, (steps, 3))
    for action in actions:
        obs, reward, terminated, truncated, _ = vector_env.step(action)
        observations.append(obs)
        rewards.append(reward)
    vector_env.close()
    return np.stack(observations), np.stack(rewards)


def _make():
    return mo_gym.make("gpbppo:gpbppo/gather-2obj-v0")


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # the workers never touch JAX
@pytest.mark.parametrize(
    "context",
    ["fork", pytest.param("spawn", marks=pytest.mark.slow)],  # spawn: ~25 s loaded
)
def test_mo_async_vector_env_matches_the_sync_one(context):
    """Workers started with fork (after JAX is loaded in this process) and with spawn (which
    import nothing of ours before unpickling the env's constructor) run the same episodes."""
    from mo_gymnasium.wrappers.vector import MOAsyncVectorEnv, MOSyncVectorEnv

    steps = 30  # past the horizon: every worker auto-resets once
    sync_obs, sync_rewards = _vector_rollout(MOSyncVectorEnv([_make] * 3), steps)
    assert sync_obs.shape == (steps + 1, 3, 8, 8, 4) and sync_rewards.shape == (steps, 3, 2)
    assert sync_rewards.sum() > 0
    async_obs, async_rewards = _vector_rollout(
        MOAsyncVectorEnv([_make] * 3, context=context), steps
    )
    np.testing.assert_array_equal(async_obs, sync_obs)
    np.testing.assert_array_equal(async_rewards, sync_rewards)


def test_registered_variant_is_a_gymnasium_id():
    name = gpbppo.register("gym-walled-test", WALLED)
    env = gymnasium.make(f"gpbppo/{name}", obs_format="flat")
    assert env.spec.max_episode_steps == WALLED.max_steps
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6 * 7 * 5,)
    assert env.unwrapped.gathering_spec == WALLED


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
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(1.5)
    assert env.step(np.int64(2))[1].shape == (2,)  # NumPy integers are actions too
    with pytest.raises(RuntimeError, match="reset"):
        GatheringGymEnv().step(0)
