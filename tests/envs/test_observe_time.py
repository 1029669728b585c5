"""The time-to-go observation plane and the terminal horizon (``GatheringSpec.observe_time``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.registry import load_env, make
from gpbppo.evaluation.episodes import without_truncation


def test_time_plane_counts_down_and_horizon_terminates():
    env, params = make("gather-2obj", observe_time=True)
    assert env.observation_shape == (8, 8, 5)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    assert np.all(obs[..., -1] == 1.0)
    plain_env, plain_params = make("gather-2obj")
    plain_obs, _ = plain_env.reset(jax.random.PRNGKey(0), plain_params)
    np.testing.assert_array_equal(obs[..., :-1], plain_obs)  # the same scene, one plane more
    for t in range(1, 26):
        obs, state, _, terminated, truncated = env.step(None, state, jnp.int32(0), params)
        assert float(obs[0, 0, -1]) == pytest.approx((25 - t) / 25)
        assert not bool(truncated)
        assert bool(terminated) == (t == 25)


def test_thesis_env_truncates_without_time_plane():
    env, params = make("gather-2obj")
    assert env.observation_shape == (8, 8, 4)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    for _ in range(25):
        _, state, _, terminated, truncated = env.step(None, state, jnp.int32(0), params)
    assert bool(truncated) and not bool(terminated)


def test_lifted_limit_keeps_the_trained_time_to_go():
    """Evaluation lifts the env's limit past the horizon; the plane still counts down to 0 at
    the horizon the policy was trained with, and never below."""
    env, params = make("gather-3obj", observe_time=True)
    params = without_truncation(params, 60)
    _, state = env.reset(jax.random.PRNGKey(1), params)
    for t in range(1, 46):
        obs, state, *_ = env.step(None, state, jnp.int32(1), params)
        assert float(obs[0, 0, -1]) == pytest.approx(max(40 - t, 0) / 40)


def test_observe_time_needs_a_gathering_grid():
    with pytest.raises(ValueError, match="gathering"):
        load_env("deep-sea-treasure-v0", "auto", observe_time=True)
    assert load_env("gather-2obj", "auto", observe_time=True).env.observation_shape[-1] == 5


def test_a_run_that_observes_time_trains_reloads_and_evaluates(tmp_path):
    from conftest import TINY

    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.policy import load_policy
    from gpbppo.ppo import PPOConfig
    from gpbppo.training import train

    config = PPOConfig(**{**TINY, "observe_time": True})
    train(config, seed=0, out=tmp_path / "run", progress=False)
    policy = load_policy(tmp_path / "run")
    assert policy.config.observe_time and policy.env.observation_shape[-1] == 5
    results = evaluate(policy, np.array([[1.0, 0.0]]), 4, jax.random.PRNGKey(0))
    assert results.returns.shape == (1, 4) and np.isfinite(results.returns).all()
