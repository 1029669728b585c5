"""Learning from other preferences (``relabel_preferences``, arm (c) of the ablation): the
truncated-importance GAE against a plain loop, relabelling by the played preference reducing to
the on-policy batch and loss, the random stream of runs without it, and the config's checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY

from gpbppo.cli.fields import parse_value
from gpbppo.networks import layer_names
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.ppo.losses import gae
from gpbppo.ppo.state import Relabel


def reference_vtrace(rewards, values, next_values, terminated, done, gamma, lam, rho):
    """V-trace with truncation 1 written as a plain loop over its definition:
    v_t - V_t = rho_t delta_t + gamma c_t (v_{t+1} - V_{t+1}), c_t = lam rho_t, cut at ends."""
    corrections = np.zeros_like(rewards)
    running = np.zeros_like(rewards[0])
    for t in reversed(range(len(rewards))):
        bootstrap = 0.0 if terminated[t] else gamma * next_values[t]
        delta = rewards[t] + bootstrap - values[t]
        later = 0.0 if done[t] else running
        running = rho[t] * delta + gamma * lam * rho[t] * later
        corrections[t] = running
    return corrections


def test_importance_weighted_gae_is_vtrace_and_gae_when_the_weights_are_one():
    rng = np.random.default_rng(3)
    steps, envs = 14, 3
    rewards, values, next_values = (
        rng.normal(size=(steps, envs)).astype(np.float32) for _ in range(3)
    )
    terminated = np.zeros((steps, envs), bool)
    done = np.zeros((steps, envs), bool)
    terminated[5, 0] = done[5, 0] = True
    done[9, 1] = True  # truncated: bootstraps from next_values
    rho = rng.uniform(0.0, 1.0, size=(steps, envs)).astype(np.float32)
    args = (jnp.asarray(terminated), jnp.asarray(done), 0.99, 0.9)
    adv, targets = gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), *args, jnp.asarray(rho)
    )
    for n in range(envs):
        expected = reference_vtrace(
            rewards[:, n], values[:, n], next_values[:, n], terminated[:, n], done[:, n],
            0.99, 0.9, rho[:, n],
        )  # fmt: skip
        np.testing.assert_allclose(np.asarray(adv)[:, n], expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(targets), np.asarray(adv) + values, rtol=1e-6)
    on_policy, _ = gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), *args)
    ones, _ = gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), *args,
        jnp.ones((steps, envs)),
    )  # fmt: skip
    np.testing.assert_array_equal(np.asarray(ones), np.asarray(on_policy))
    # a weight of 0 cuts the step out: no advantage there, nothing flows through it
    cut = rho.copy()
    cut[6] = 0.0
    adv_cut, _ = gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), *args,
        jnp.asarray(cut),
    )  # fmt: skip
    np.testing.assert_array_equal(np.asarray(adv_cut)[6], 0.0)


@pytest.fixture(scope="module")
def played():
    """A trainer whose envs keep their preference over the whole rollout, one rollout of it
    and its on-policy batch (each computed by one compiled program: op by op, the scans and
    maps of a rollout take a minute)."""
    config = PPOConfig(**{**TINY, "resample_every": 1000})
    ppo = PPO.create(config)
    runner = ppo.init(jax.random.PRNGKey(1))
    runner, traj = jax.jit(lambda r: jax.lax.scan(ppo._env_step, r, None, config.num_steps))(runner)
    _, batch, _ = jax.jit(ppo.batch)(runner, traj)
    return ppo, runner, traj, batch


def test_relabelling_by_the_played_preference_gives_back_the_on_policy_batch(played):
    ppo, runner, traj, batch = played
    c = ppo.config
    preference = traj.preference[0]  # (N, K), held over the rollout
    np.testing.assert_array_equal(
        np.asarray(traj.preference), np.broadcast_to(preference, traj.preference.shape)
    )
    relabel = jax.jit(ppo.relabel)(
        runner.params, traj, traj.reward, jnp.stack([preference, preference])
    )
    assert relabel.advantage.shape == (c.num_steps, c.num_envs, 2)
    assert relabel.target.shape == (c.num_steps, c.num_envs, 2, 2)
    for m in range(2):
        np.testing.assert_allclose(
            np.asarray(relabel.log_prob[:, :, m]), np.asarray(traj.log_prob), atol=1e-5
        )
        np.testing.assert_allclose(
            np.asarray(relabel.advantage[:, :, m]).reshape(-1),
            np.asarray(batch.advantage),
            rtol=1e-4,
            atol=1e-5,
        )
        np.testing.assert_allclose(
            np.asarray(relabel.target[:, :, m]).reshape(-1, 2),
            np.asarray(batch.target),
            rtol=1e-4,
            atol=1e-5,
        )
    # another preference: the advantage is scalarised by it (objective 2 is worthless at
    # [1, 0]) and the log-probabilities are the acting parameters' under it
    other = jnp.broadcast_to(jnp.asarray([1.0, 0.0]), preference.shape)
    relabel = jax.jit(ppo.relabel)(runner.params, traj, traj.reward, other[None])
    assert not np.allclose(np.asarray(relabel.advantage[..., 0]), 0.0)
    assert not np.allclose(
        np.asarray(relabel.advantage[..., 0]),
        np.asarray(batch.advantage).reshape(c.num_steps, c.num_envs),
    )
    np.testing.assert_array_equal(
        np.asarray(relabel.preference[..., 0, :]),
        np.broadcast_to([1.0, 0.0], traj.preference.shape),
    )
    dist_params, _ = ppo.network.apply(runner.params, traj.obs[0], relabel.preference[0, :, 0])
    expected = jax.nn.log_softmax(dist_params)[jnp.arange(c.num_envs), traj.action[0]]
    np.testing.assert_allclose(
        np.asarray(relabel.log_prob[0, :, 0]), np.asarray(expected), atol=1e-5
    )


def test_the_loss_of_a_batch_relabelled_by_its_own_preference_is_the_on_policy_loss(played):
    """Every (transition, preference) pair weighs the same: M copies of the batch under its own
    preference leave the loss and its gradient as they are."""
    ppo, runner, _, batch = played
    m = 3
    copies = lambda x: jnp.repeat(x[:, None], m, axis=1)  # noqa: E731
    relabelled = batch.replace(
        relabel=Relabel(
            preference=copies(batch.preference),
            log_prob=copies(batch.log_prob),
            advantage=copies(batch.advantage),
            target=copies(batch.target),
        )
    )
    loss_and_grad = jax.jit(jax.value_and_grad(ppo.loss, has_aux=True))
    (plain_loss, plain_info), plain_grad = loss_and_grad(runner.params, batch)
    (loss, info), relabelled_grad = loss_and_grad(runner.params, relabelled)
    np.testing.assert_allclose(float(loss), float(plain_loss), rtol=1e-5)
    for name in ("losses/policy_loss", "losses/value_loss", "losses/entropy"):
        np.testing.assert_allclose(float(info[name]), float(plain_info[name]), rtol=1e-5, atol=1e-7)
    for a, b in zip(jax.tree.leaves(plain_grad), jax.tree.leaves(relabelled_grad), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-6)
    # a different relabelled advantage changes the gradient (at ratio 1 the surrogate's value
    # is minus the normalised advantages' mean, 0 either way: its gradient is what differs)
    flipped = relabelled.replace(
        relabel=relabelled.relabel.replace(advantage=-copies(batch.advantage))
    )
    actor = layer_names(ppo.network)["actor_output"]
    _, flipped_grad = loss_and_grad(runner.params, flipped)
    assert any(
        not np.allclose(a, b, atol=1e-6)
        for a, b in zip(
            jax.tree.leaves(flipped_grad["params"][actor]),
            jax.tree.leaves(plain_grad["params"][actor]),
            strict=True,
        )
    )


def test_an_update_with_relabelling_trains_and_without_it_keeps_its_random_stream():
    base = PPOConfig(**TINY)
    ppo = PPO.create(base)
    relabelling = PPO.create(base.replace(relabel_preferences=2))
    runner = ppo.init(jax.random.PRNGKey(0))
    # the same rollout either way (the other preferences come from a split of the key taken
    # after it); the relabelled batch is (B, M, ...) beside the on-policy one
    plain_runner, plain_batch, _ = jax.jit(ppo.collect)(runner)
    relabel_runner, batch, _ = jax.jit(relabelling.collect)(runner)
    assert plain_batch.relabel is None
    np.testing.assert_array_equal(np.asarray(plain_batch.obs), np.asarray(batch.obs))
    np.testing.assert_array_equal(np.asarray(plain_batch.action), np.asarray(batch.action))
    assert not np.array_equal(np.asarray(plain_runner.key), np.asarray(relabel_runner.key))
    assert batch.relabel.advantage.shape == (base.batch_size, 2)
    assert batch.relabel.preference.shape == (base.batch_size, 2, 2)
    np.testing.assert_allclose(np.asarray(batch.relabel.preference).sum(-1), 1.0, rtol=1e-5)
    # the epochs learn from it: finite metrics, parameters moved
    learnt, metrics = jax.jit(relabelling.learn)(relabel_runner, batch)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(metrics))
    assert any(
        not np.allclose(a, b)
        for a, b in zip(jax.tree.leaves(runner.params), jax.tree.leaves(learnt.params), strict=True)
    )


@pytest.mark.parametrize("value", [-1, True, 1.5])
def test_relabel_preferences_must_be_a_count(value):
    with pytest.raises(ValueError, match="relabel_preferences must be an integer >= 0"):
        PPOConfig(relabel_preferences=value).validate()


def test_relabelling_needs_sampled_preferences_and_has_a_memory_guard():
    with pytest.raises(ValueError, match="needs GPB PPO"):
        PPOConfig(relabel_preferences=1, preference=(1.0, 0.0)).validate(2)
    assert parse_value("relabel_preferences", "4") == 4
    with pytest.raises(ValueError, match="at most 64"):
        parse_value("relabel_preferences", "1000")
