"""Continuous actions in the one learner (issue 19): the action distributions, the Gaussian
head, observation normalisation, a continuous probe whose optimal action depends on ``w``, and
MuJoCo through MO-Gymnasium on the host path."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from gpbppo.distributions import Categorical, DiagGaussian, GaussianHead, _log1m_tanh_squared
from gpbppo.envs.functional import AutoReset
from gpbppo.networks import (
    OBS_STATS,
    MLPActorCritic,
    action_distribution,
    init_params,
    layer_names,
    make_network,
    update_observation_stats,
)
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO


# ------------------------------------------------------------------------- distributions
def test_categorical_matches_scipy_and_the_softmax():
    logits = jnp.array([[0.3, -1.2, 2.0], [0.0, 0.0, 0.0]])
    dist = Categorical(logits)
    probs = np.asarray(jax.nn.softmax(logits))
    action = jnp.array([2, 1])
    np.testing.assert_allclose(dist.log_prob(action), np.log(probs[[0, 1], [2, 1]]), rtol=1e-6)
    np.testing.assert_allclose(dist.entropy(), stats.entropy(probs, axis=-1), rtol=1e-6)
    np.testing.assert_array_equal(dist.mode(), [2, 0])
    assert dist.action_shape == () and dist.dtype == jnp.int32
    samples = dist.sample(jax.random.PRNGKey(0))
    assert samples.shape == (2,) and samples.dtype == jnp.int32
    # the trainer's former draw, bit for bit: discrete runs are unchanged
    np.testing.assert_array_equal(samples, jax.random.categorical(jax.random.PRNGKey(0), logits))


def test_gaussian_log_prob_and_entropy_match_scipy():
    mean = jnp.array([[0.5, -1.0, 2.0]])
    log_std = jnp.array([[0.0, -0.7, 0.4]])
    action = jnp.array([[0.1, -1.3, 3.5]])
    dist = DiagGaussian(mean, log_std)
    std = np.exp(np.asarray(log_std))
    expected = stats.norm.logpdf(np.asarray(action), np.asarray(mean), std).sum(-1)
    np.testing.assert_allclose(dist.log_prob(action), expected, rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), stats.norm.entropy(scale=std).sum(-1), rtol=1e-6)
    np.testing.assert_array_equal(dist.mode(), mean)
    assert dist.action_shape == (3,) and dist.dtype == jnp.float32


def test_gaussian_samples_have_its_mean_and_std():
    dist = DiagGaussian(jnp.full((20_000, 2), 0.7), jnp.log(jnp.full((20_000, 2), 0.3)))
    samples = np.asarray(dist.sample(jax.random.PRNGKey(3)))
    np.testing.assert_allclose(samples.mean(0), 0.7, atol=0.01)
    np.testing.assert_allclose(samples.std(0), 0.3, atol=0.01)


def test_squashed_gaussian_density_has_the_tanh_correction_and_integrates_to_one():
    mean, log_std = 0.4, np.log(0.8)
    dist = DiagGaussian(jnp.array([[mean]]), jnp.array([[log_std]]), squash=True)

    log_density = jax.jit(lambda a: dist.log_prob(jnp.reshape(a, (1, 1)))[0])
    # float32 densities: ask quad for no more than float32 can give
    density = lambda a: float(jnp.exp(log_density(a)))  # noqa: E731
    total, _ = integrate.quad(density, -1.0, 1.0, epsabs=1e-5, epsrel=1e-5, limit=200)
    assert abs(total - 1.0) < 1e-3
    a = np.array([-0.9, -0.2, 0.0, 0.6, 0.99])
    expected = stats.norm.logpdf(np.arctanh(a), mean, 0.8) - np.log(1.0 - a**2)
    got = [float(dist.log_prob(jnp.array([[v]], jnp.float32))[0]) for v in a]
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)
    samples = np.asarray(
        DiagGaussian(jnp.zeros((1000, 2)), jnp.full((1000, 2), 1.5), True).sample(
            jax.random.PRNGKey(0)
        )
    )
    assert np.all(np.abs(samples) <= 1.0)
    # entropy: the base Gaussian's (documented), whatever the squashing
    np.testing.assert_allclose(dist.entropy(), stats.norm.entropy(scale=0.8), rtol=1e-6)
    np.testing.assert_allclose(dist.mode(), np.tanh([[mean]]), rtol=1e-6)


def test_the_tanh_correction_is_stable_where_tanh_saturates():
    u = np.array([-30.0, -9.0, -1.0, 0.0, 2.0, 9.0, 30.0])
    got = np.asarray(_log1m_tanh_squared(jnp.asarray(u, jnp.float32)))
    # exact: log(1 - tanh^2) = log(sech^2) = 2 log 2 - 2 |u| - 2 log(1 + exp(-2 |u|))
    exact = 2 * np.log(2) - 2 * np.abs(u) - 2 * np.log1p(np.exp(-2 * np.abs(u)))
    np.testing.assert_allclose(got, exact, rtol=1e-5)
    assert np.isfinite(got).all()
    # an action stored at the edge of (-1, 1) keeps a finite log-probability and gradient
    dist = DiagGaussian(jnp.zeros((1, 1)), jnp.zeros((1, 1)), squash=True)
    assert np.isfinite(float(dist.log_prob(jnp.ones((1, 1)))[0]))
    grad = jax.grad(
        lambda m: DiagGaussian(m, jnp.zeros((1, 1)), True).log_prob(jnp.ones((1, 1))).sum()
    )
    assert np.isfinite(np.asarray(grad(jnp.zeros((1, 1))))).all()


# -------------------------------------------------------------------------------- network
def _mlp(**changes) -> MLPActorCritic:
    return MLPActorCritic(
        **{
            "num_actions": 3,
            "num_objectives": 2,
            "observation_low": (-1.0,) * 5,
            "observation_high": (1.0,) * 5,
            "mlp_features": (16, 16),
            "head_features": 8,
            **changes,
        }
    )


def test_gaussian_head_keeps_the_layer_names_and_adds_a_log_std():
    discrete, continuous = _mlp(), _mlp(gaussian=GaussianHead(log_std_init=-0.5))
    key = jax.random.PRNGKey(0)
    p_discrete = init_params(discrete, key, (5,))["params"]
    p_continuous = init_params(continuous, key, (5,))["params"]
    assert set(layer_names(continuous).values()) <= set(p_continuous)
    assert set(p_continuous) - set(p_discrete) == {"log_std"}
    np.testing.assert_array_equal(p_continuous["log_std"], [-0.5] * 3)
    for name in layer_names(discrete).values():  # same layers, same initial values
        np.testing.assert_array_equal(p_discrete[name]["kernel"], p_continuous[name]["kernel"])
    obs, w = jnp.zeros((4, 5)), jnp.full((4, 2), 0.5)
    logits, values = discrete.apply({"params": p_discrete}, obs, w)
    assert logits.shape == (4, 3) and values.shape == (4, 2)
    (mean, log_std), values = continuous.apply({"params": p_continuous}, obs, w)
    assert mean.shape == log_std.shape == (4, 3) and values.shape == (4, 2)
    np.testing.assert_array_equal(log_std, -0.5)
    dist = action_distribution(continuous, (mean, log_std))
    assert isinstance(dist, DiagGaussian) and not dist.squash
    assert isinstance(action_distribution(discrete, logits), Categorical)


def test_state_dependent_log_std_is_an_output_of_the_actor_layer():
    net = _mlp(gaussian=GaussianHead(squash=True, log_std_init=-1.0, state_dependent_std=True))
    variables = init_params(net, jax.random.PRNGKey(1), (5,))
    params = variables["params"]
    assert "log_std" not in params
    actor = params[layer_names(net)["actor_output"]]["kernel"]
    assert actor.shape[-1] == 6  # mean and log-std of 3 dimensions
    obs = jax.random.normal(jax.random.PRNGKey(2), (4, 5))
    (mean, log_std), _ = net.apply(variables, obs, jnp.full((4, 2), 0.5))
    # the output layer starts near zero (gain 0.01): the log-std near its init, varying by state
    np.testing.assert_allclose(log_std, -1.0, atol=0.05)
    assert float(jnp.std(log_std[:, 0])) > 0
    assert action_distribution(net, (mean, log_std)).squash


def test_make_network_reads_the_action_space_and_refuses_grids():
    class Spec:
        observation_shape, observation_low, observation_high = (5,), (-1.0,) * 5, (1.0,) * 5
        num_actions, num_objectives, action_shape = 3, 2, (3,)

    config = PPOConfig(squash_actions=True, log_std_init=-0.3, normalize_observations=True)
    net = make_network(config, Spec())
    assert net.gaussian == GaussianHead(True, -0.3, False) and net.normalize_observations
    Spec.observation_shape = (4, 4, 3)
    with pytest.raises(ValueError, match="vector observations"):
        make_network(config, Spec())


def test_observation_statistics_are_the_running_mean_and_variance():
    net = _mlp(normalize_observations=True)
    variables = init_params(net, jax.random.PRNGKey(0), (5,))
    assert set(variables[OBS_STATS]) == {"mean", "var", "count"}
    batches = [np.random.default_rng(i).normal(i, 1 + i, (64, 5)) for i in range(3)]
    for batch in batches:
        variables = update_observation_stats(variables, jnp.asarray(batch, jnp.float32))
    seen = np.concatenate(batches)
    np.testing.assert_allclose(variables[OBS_STATS]["mean"], seen.mean(0), rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(variables[OBS_STATS]["var"], seen.var(0), rtol=1e-3)
    # the network standardises with them: as the same network without normalisation (whose
    # bounds (-1, 1) leave its input as it is) fed the standardised observations
    params = {"params": variables["params"]}
    obs, w = seen[:4], jnp.full((4, 2), 0.5)
    ours = net.apply(variables, jnp.asarray(obs, jnp.float32), w)
    standardised = jnp.asarray((obs - seen.mean(0)) / seen.std(0), jnp.float32)
    reference = _mlp().apply(params, standardised, w)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(reference), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-4)
    # a network without normalisation has no statistics to update
    assert update_observation_stats(params, standardised) is params


# ---------------------------------------------------------------------- the probe learner
class TargetProbe(AutoReset):
    """A one-step continuous probe: action ``a (1,)``, reward ``(-(a - 1)^2, -(a + 1)^2)``.

    At preference ``w`` the scalarised reward is ``-(a - (w_1 - w_2))^2 + const``: the optimal
    action ``a* = w_1 - w_2`` depends on ``w``, and a policy that ignores ``w`` is at best
    ``a = 0`` everywhere, mean error ``E|w_1 - w_2| = 0.5`` over the 0.1 grid's ``w``.
    """

    num_objectives, num_actions, action_shape = 2, 1, (1,)
    action_low, action_high = (-1.0,), (1.0,)
    observation_shape, observation_low, observation_high = (1,), (-1.0,), (1.0,)

    def reset(self, key, params):
        return jnp.zeros((1,), jnp.float32), jnp.zeros((), jnp.int32)

    def step(self, key, state, action, params):
        a = action[0]
        reward = jnp.stack([-((a - 1.0) ** 2), -((a + 1.0) ** 2)])
        return jnp.zeros((1,), jnp.float32), state, reward, jnp.asarray(True), jnp.asarray(False)


PROBE = dict(
    total_steps=7680,  # 60 updates of 16 envs x 8 steps
    num_envs=16,
    num_steps=8,
    num_minibatches=2,
    num_epochs=4,
    learning_rate=3e-3,
    ent_coef=0.0,
    clip_eps=0.2,
    gamma=0.0,
    gae_lambda=0.0,
    mlp_features=(32,),
    head_features=32,
)
PROBE_THRESHOLD = 0.1  # mean |greedy a - a*| over the 0.1 grid; ignoring w gives 0.5


def _probe_error(config: PPOConfig, params) -> float:
    """Mean ``|a - a*|`` of the greedy actions of ``Policy`` at 11 preferences."""
    env = TargetProbe()
    policy = policy_from_params(config, params, env=env, env_params=None)
    first = np.linspace(0.0, 1.0, 11, dtype=np.float32)
    w = np.stack([first, 1.0 - first], axis=1)
    action = np.asarray(policy.act(np.zeros((11, 1)), w, jax.random.PRNGKey(0), greedy=True))
    assert action.shape == (11, 1) and action.dtype == np.float32
    return float(np.abs(action[:, 0] - (w[:, 0] - w[:, 1])).mean())


def _train_probe(config: PPOConfig, trainer=PPO):
    env = TargetProbe()
    ppo = trainer(config, env, None, make_network(config, env))
    runner = ppo.init(jax.random.PRNGKey(0))
    before = _probe_error(config, runner.params)
    runner, metrics = ppo.run(runner, config.num_updates)
    return before, _probe_error(config, runner.params), metrics


def test_gpb_ppo_learns_the_preference_dependent_continuous_action():
    config = PPOConfig(**PROBE)
    before, after, metrics = _train_probe(config)
    assert before > 0.4  # the untrained policy is as bad as ignoring w
    assert after < PROBE_THRESHOLD, after
    # the Gaussian narrowed as it learned (entropy of the base Gaussian, one dimension)
    assert float(metrics["losses/entropy"][-1]) < float(metrics["losses/entropy"][0])


class _FlippedAdvantagePPO(PPO):
    """A broken trainer: the advantage's sign is flipped in the loss (a sign error of the
    policy gradient), everything else as ``PPO``."""

    def loss(self, params, batch):
        return super().loss(params, batch.replace(advantage=-batch.advantage))


@pytest.mark.slow
def test_a_broken_trainer_does_not_reach_the_threshold():
    _, after, _ = _train_probe(PPOConfig(**PROBE), trainer=_FlippedAdvantagePPO)
    assert after > 2 * PROBE_THRESHOLD


# --------------------------------------------------------------------------------- config
def test_the_mujoco_preset_is_cleanrls_continuous_ppo():
    config = PPOConfig.from_preset("mujoco").validate(2)
    assert (config.num_envs * config.num_steps, config.num_epochs, config.num_minibatches) == (
        2048,
        10,
        32,
    )
    assert (config.gamma, config.gae_lambda, config.clip_eps, config.ent_coef) == (
        0.99,
        0.95,
        0.2,
        0.0,
    )
    assert config.normalize_observations and config.normalize_rewards
    assert not config.squash_actions and config.log_std_init == 0.0


def test_configs_written_before_the_continuous_fields_still_load():
    old = PPOConfig().to_dict()
    for name in ("squash_actions", "log_std_init", "state_dependent_std", "normalize_observations"):
        old.pop(name)
    assert PPOConfig.from_dict(old) == PPOConfig()


# ---------------------------------------------------------------------------- MuJoCo runs
def _require_mujoco(monkeypatch, tmp_path):
    """Skip without MuJoCo; else run in ``tmp_path``: MuJoCo writes its warnings (its models'
    deprecated ``settotalmass``) to ``MUJOCO_LOG.TXT`` in the working directory."""
    pytest.importorskip("mo_gymnasium")
    pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)


def test_mujoco_host_spec_has_the_box_action_space(monkeypatch, tmp_path):
    _require_mujoco(monkeypatch, tmp_path)
    from gpbppo.envs.mo_gym import HostVectorEnv, host_spec

    spec = host_spec("mo-hopper-2obj-v5")
    assert spec.continuous and spec.action_shape == (3,) and spec.num_actions == 3
    assert (spec.action_low, spec.action_high) == ((-1.0,) * 3, (1.0,) * 3)
    np.testing.assert_array_equal(spec.env_action([2.0, -3.0, 0.25]), [1.0, -1.0, 0.25])
    envs = HostVectorEnv(spec, 2)
    try:
        envs.reset(seed=0)
        obs, reward, *_ = envs.step(np.full((2, 3), 5.0, np.float32))  # clipped, not refused
        assert obs.shape == (2, 11) and reward.shape == (2, 2)
    finally:
        envs.close()


@pytest.mark.slow
def test_mujoco_smoke_run_trains_checkpoints_resumes_and_evaluates(tmp_path, capsys, monkeypatch):
    _require_mujoco(monkeypatch, tmp_path)
    from gpbppo.cli import main
    from gpbppo.policy import load_policy

    out = tmp_path / "hopper"
    tiny = [
        "--preset", "mujoco", "--env", "mo-hopper-2obj-v5", "--out", str(out), "--seed", "1",
        "--num-envs", "2", "--set", "num_steps=32", "--set", "num_minibatches=2",
        "--set", "num_epochs=2", "--steps", "192", "--quiet",
    ]  # fmt: skip
    assert main(["train", *tiny]) == 0
    policy = load_policy(out)
    assert policy.meta["update"] == 3 and policy.network.gaussian is not None
    # the observation statistics are in the checkpoint: 3 updates x 64 observations taken in
    np.testing.assert_allclose(float(policy.params[OBS_STATS]["count"]), 192, rtol=1e-4)
    # an interrupted run: without its newest checkpoint it resumes from the first and
    # finishes where it would have
    sorted((out / "checkpoints").glob("*.npz"))[-1].unlink()
    assert load_policy(out).meta["update"] == 0
    assert main(["train", "--resume", str(out), "--quiet"]) == 0
    assert load_policy(out).meta["update"] == 3
    capsys.readouterr()
    args = ["evaluate", str(out), "--weights", "3", "--episodes", "1", "--eum-weights", "0"]
    assert main([*args, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["reference_point"] == [-100.0, -100.0] and report["gamma"] == 0.99
    assert len(report["discounted_returns"]) == 3
    assert np.isfinite(report["metrics"]["eval/hypervolume"])


def test_without_mujoco_a_mujoco_id_is_one_clear_line(tmp_path):
    pytest.importorskip("mo_gymnasium")
    # a process in which `import mujoco` fails, as where the extra is not installed
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "from gpbppo.cli import main\n"
        f"sys.exit(main(['train', '--env', 'mo-hopper-2obj-v5', '--out', {str(tmp_path / 'r')!r}]))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert "Traceback" not in done.stderr, done.stderr
    assert any("pip install 'gpbppo[mujoco]'" in line for line in lines), done.stderr
