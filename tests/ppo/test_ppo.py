"""The trainer: preference schedule, one code path for GPB/standard PPO, vmapped runs,
determinism, config validation, and learning on a probe environment with a known optimum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY, scene

from gpbppo.envs.gathering import EnvParams, GatheringEnv
from gpbppo.evaluation.rollout import evaluate
from gpbppo.networks import make_network
from gpbppo.policy import Policy
from gpbppo.ppo import PPO, PPOConfig, RunnerState, make_train


def rollout(ppo, runner, steps):
    return jax.lax.scan(ppo._env_step, runner, None, steps)


def test_gpb_resamples_each_env_every_four_episodes():
    ppo = PPO.create(PPOConfig(**TINY))
    runner = ppo.init(jax.random.PRNGKey(0))
    _, traj = rollout(ppo, runner, 25 * 13)
    prefs = np.asarray(traj.preference)  # (T, N, K)
    done = np.asarray(traj.done)
    changed = np.any(prefs[1:] != prefs[:-1], axis=-1)  # (T-1, N)
    episodes_done = np.cumsum(done, axis=0)[:-1]
    expected = done[:-1] & (episodes_done % 4 == 0)
    np.testing.assert_array_equal(changed, expected)
    assert expected.sum() == 3 * ppo.config.num_envs  # at episodes 4, 8, 12
    # envs hold different preferences
    assert len({tuple(p) for p in prefs[0]}) == ppo.config.num_envs


def test_standard_ppo_is_the_same_trainer_with_a_fixed_preference():
    ppo = PPO.create(PPOConfig(preference=(0.7, 0.3), **TINY))
    runner = ppo.init(jax.random.PRNGKey(0))
    _, traj = rollout(ppo, runner, 120)
    np.testing.assert_allclose(
        np.asarray(traj.preference), np.broadcast_to([0.7, 0.3], (120, 4, 2))
    )


def test_the_preference_mode_is_explicit_and_old_run_files_keep_theirs():
    assert PPOConfig().preference_mode == "sampled" and not PPOConfig().is_standard_ppo
    fixed = PPOConfig(preference=(0.7, 0.3))
    assert fixed.preference_mode == "fixed" and fixed.is_standard_ppo
    # run.json configs as earlier versions wrote them: preference null or a list
    old = PPOConfig().to_dict()
    assert PPOConfig.from_dict({**old, "preference": None}).preference_mode == "sampled"
    assert PPOConfig.from_dict({**old, "preference": [0.7, 0.3]}) == fixed


def test_a_fixed_preference_lives_in_the_runner_state_rows_only():
    """No placeholder state: standard PPO's preference is ``RunnerState.preference`` (every
    row), GPB PPO has nothing but its sampled rows; a per-run preference is validated."""
    assert "fixed_preference" not in RunnerState.__dataclass_fields__
    gpb = PPO.create(PPOConfig(**TINY))
    with pytest.raises(ValueError, match="samples them"):
        gpb.init(jax.random.PRNGKey(0), (0.5, 0.5))
    ppo = PPO.create(PPOConfig(preference=(0.7, 0.3), **TINY))
    runner = ppo.init(jax.random.PRNGKey(0), (0.2, 0.8))
    np.testing.assert_array_equal(runner.preference, np.full((4, 2), [0.2, 0.8], np.float32))
    with pytest.raises(ValueError, match="sums to"):
        ppo.init(jax.random.PRNGKey(0), (0.2, 0.7))


def test_building_a_trainer_validates_its_config_against_the_env():
    env, params = corridor_probe()
    config = PPOConfig(preference=(0.2, 0.3, 0.5))
    with pytest.raises(ValueError, match="has 3 entries but the environment has 2"):
        PPO(config, env, params, make_network(config, env))


def test_vmapped_runs_equal_sequential_runs():
    ppo = PPO.create(PPOConfig(preference=(1.0, 0.0), **TINY))
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    prefs = [(1.0, 0.0), (0.5, 0.5), (0.2, 0.8)]
    many, many_metrics = ppo.run_many(ppo.init_many(keys, prefs), 4)
    for i, (key, pref) in enumerate(zip(keys, prefs, strict=True)):
        one, metrics = ppo.run(ppo.init(key, pref), 4)
        for a, b in zip(jax.tree.leaves(one.params), jax.tree.leaves(many.params), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=2e-4, atol=2e-6)
        np.testing.assert_allclose(
            metrics["charts/episodic_return"], many_metrics["charts/episodic_return"][i], rtol=1e-5
        )


def test_training_is_reproducible_from_the_seed():
    ppo = PPO.create(PPOConfig(**TINY))
    a, _ = ppo.run(ppo.init(jax.random.PRNGKey(7)), 3)
    b, _ = ppo.run(ppo.init(jax.random.PRNGKey(7)), 3)
    c, _ = ppo.run(ppo.init(jax.random.PRNGKey(8)), 3)
    leaves = zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True)
    assert all(np.array_equal(x, y) for x, y in leaves)
    assert not np.array_equal(jax.tree.leaves(a.params)[0], jax.tree.leaves(c.params)[0])


def test_make_train_is_one_pure_function():
    train = jax.jit(make_train(PPOConfig(**{**TINY, "total_steps": 256})))
    runner, metrics = train(jax.random.PRNGKey(0))
    assert int(runner.update) == 4
    assert metrics["charts/episodic_return"].shape == (4,)
    assert np.isfinite(np.asarray(metrics["losses/value_loss"])).all()


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(num_minibatches=3), "num_minibatches=3 must divide"),
        (dict(gamma=1.5), "gamma must be in"),
        (dict(sampling="0.2"), "sampling must be one of"),
        (dict(preference=(0.5, 0.6)), "sums to"),
        (dict(num_envs=0), "num_envs must be a positive integer"),
        (dict(value_loss="huber"), "value_loss must be one of"),
        (dict(total_steps=10), "below one update"),
    ],
)
def test_config_validation_names_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        PPOConfig(**{**TINY, **changes}).validate(2)


def test_preference_length_must_match_env():
    with pytest.raises(ValueError, match="2 entries but the environment has 3"):
        PPO.create(PPOConfig(env_id="gather-3obj", preference=(0.5, 0.5)))


# --------------------------------------------------------------------------- probe env
def corridor_probe():
    """1x3 corridor, one item per objective, one step per episode.

    The agent must collect towards the preferred item: the optimal mean return at [1,0] and at
    [0,1] is 2/3 (agent in the middle: always; at an end: the adjacent item half the time). A
    policy that ignores the preference gets at most 2/3 at one and 1/3 at the other.
    """
    env = GatheringEnv(height=1, width=3, num_objectives=2, items_per_objective=1)
    params = EnvParams(
        walls=jnp.zeros((1, 3), bool),
        max_steps=jnp.asarray(1, jnp.int32),
        region_map=jnp.zeros((1, 3), jnp.int32),
    )
    return env, params


@pytest.mark.parametrize("value_loss", ["vector", "scalar"])
def test_probe_learns_a_preference_conditioned_optimum(value_loss):
    env, params = corridor_probe()
    # gamma 0: a contextual bandit (a truncated 1-step episode would otherwise bootstrap from
    # post-collect states the critic never trains on)
    config = PPOConfig(
        total_steps=40_960, num_envs=32, num_steps=8, gamma=0.0, value_loss=value_loss
    )
    ppo = PPO(config, env, params, make_network(config, env))
    runner, _ = ppo.run(ppo.init(jax.random.PRNGKey(0)), config.num_updates)
    policy = Policy(ppo.network, runner.params, config, env, params, {})
    # with the agent between the items, the preferred side is taken with high probability
    for layout, left_pref in (("1A2", [0.8, 0.2]), ("2A1", [0.2, 0.8])):
        _, _, state = scene(layout)
        obs = env.observe(state, params)
        for w, action in ((left_pref, 6), (left_pref[::-1], 7)):  # collect-left / -right
            probs = jax.nn.softmax(policy.logits(obs, w))
            assert float(probs[action]) > 0.8, (layout, w, np.asarray(probs))
    # optimum 0.6 at both; a policy ignoring w gets 0.6 at one and 0.4 at the other
    results = evaluate(policy, [[0.8, 0.2], [0.2, 0.8]], 2000, jax.random.PRNGKey(1), greedy=True)
    assert (results.returns.mean(1) > 0.57).all(), results.returns.mean(1)


@pytest.mark.parametrize("sampling", ["float", "0.05", "0.1"])
def test_three_objectives_train_with_every_sampling(sampling):
    ppo = PPO.create(PPOConfig(env_id="gather-3obj", sampling=sampling, **TINY))
    runner, metrics = ppo.run(ppo.init(jax.random.PRNGKey(0)), 2)
    assert runner.preference.shape == (4, 3)
    assert metrics["charts/objective_rewards"].shape == (2, 3)
    assert np.isfinite(np.asarray(metrics["losses/value_loss"])).all()
    if sampling != "float":
        step = float(sampling)
        w = np.asarray(runner.preference)
        np.testing.assert_allclose(np.round(w / step) * step, w, atol=1e-6)


def test_reward_normalisation_tracks_the_discounted_return():
    ppo = PPO.create(PPOConfig(normalize_rewards=True, **TINY))
    runner = ppo.init(jax.random.PRNGKey(0))
    after, metrics = ppo.run(runner, 3)
    stats = after.reward_stats
    assert float(stats.count) > float(runner.reward_stats.count) + 3 * 64 - 1
    assert float(stats.var) != 1.0 and np.isfinite(float(stats.var))
    assert np.isfinite(np.asarray(metrics["losses/value_loss"])).all()
    # the unnormalised trainer leaves the statistics untouched
    plain, _ = PPO.create(PPOConfig(**TINY)).run(runner, 1)
    assert float(plain.reward_stats.count) == float(runner.reward_stats.count)


def test_cleanrl_metrics_of_a_tiny_run(tmp_path):
    """CleanRL's ``charts/episodic_length``, ``losses/old_approx_kl`` and
    ``losses/explained_variance`` are in ``metrics.jsonl``: gather-2obj episodes are truncated
    at T = 25, so every finished episode is 25 steps long."""
    import json

    from gpbppo.ppo.train import METRIC_NAMES
    from gpbppo.training import train

    config = PPOConfig(**{**TINY, "total_steps": 4 * 16 * 6})
    train(config, seed=0, out=tmp_path, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 6 and all(set(METRIC_NAMES) <= set(row) for row in rows)
    finished = [row for row in rows if row["charts/episodes"] > 0]
    assert finished and all(row["charts/episodic_length"] == 25 for row in finished)
    assert all(row["charts/episodic_length"] == 0 for row in rows if row["charts/episodes"] == 0)
    for row in rows:
        assert np.isfinite(row["losses/old_approx_kl"]) and np.isfinite(row["losses/approx_kl"])
        assert np.isfinite(row["losses/explained_variance"])
        assert row["losses/explained_variance"] <= 1.0


def test_explained_variance_is_cleanrls():
    from gpbppo.ppo.train import explained_variance

    returns = jnp.array([[1.0, 2.0], [3.0, 6.0]])
    values = jnp.array([[1.5, 2.0], [2.0, 5.0]])
    expected = 1 - np.var(np.asarray(returns - values)) / np.var(np.asarray(returns))
    assert float(explained_variance(values, returns)) == pytest.approx(expected, rel=1e-6)
    assert float(explained_variance(returns, returns)) == 1.0  # a perfect critic
    assert float(explained_variance(values, jnp.ones((2, 2)))) == 0.0  # no variance: not NaN


def test_a_checkpoint_without_episode_length_resumes(tmp_path):
    """``episode_length`` joined the runner state after checkpoints were first written: a
    checkpoint without it resumes (zeros for the running episodes), every other metric and
    the parameters as an uninterrupted run's."""
    import json
    import shutil

    from gpbppo.checkpoint import latest_checkpoint, list_checkpoints, read_checkpoint
    from gpbppo.training import train

    config = PPOConfig(**{**TINY, "total_steps": 4 * 16 * 4})
    reference = tmp_path / "reference"
    train(config, seed=3, out=reference, chunk_updates=2, progress=False)
    copy = tmp_path / "old"
    shutil.copytree(reference, copy)
    older, newest = list_checkpoints(copy)[-2:]
    newest.unlink()
    with np.load(older) as data:
        arrays = {name: data[name] for name in data.files if name != "state/episode_length"}
    assert len(arrays) < len(np.load(older).files)
    np.savez(older, **arrays)
    train(None, out=copy, progress=False, resume=True)
    a = read_checkpoint(latest_checkpoint(reference))[1]
    b = read_checkpoint(latest_checkpoint(copy))[1]
    for name in a:
        if name != "state/episode_length":
            assert np.array_equal(a[name], b[name]), name
    skip = ("charts/SPS", "charts/episodic_length")

    def rows(run):
        lines = (run / "metrics.jsonl").read_text().splitlines()
        return [{k: v for k, v in json.loads(x).items() if k not in skip} for x in lines]

    assert rows(copy) == rows(reference)
