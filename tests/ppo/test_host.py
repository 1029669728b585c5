"""The host-side rollout path on MO-Gymnasium environments, the MLP trunk, the JAX ports as
training environments, and MORL-Baselines' evaluation protocol."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mo_gymnasium")

from gpbppo.envs.mo_gym import HostVectorEnv, host_spec  # noqa: E402
from gpbppo.envs.registry import make_env  # noqa: E402
from gpbppo.evaluation.mo import (  # noqa: E402
    equally_spaced_preferences,
    equally_spaced_weights,
    evaluate_agent,
    evaluate_front,
    known_front,
    reference_point,
)
from gpbppo.networks import (  # noqa: E402
    ActorCritic,
    MLPActorCritic,
    init_params,
    layer_names,
    make_network,
)
from gpbppo.policy import load_policy  # noqa: E402
from gpbppo.ppo import PPOConfig, make_trainer  # noqa: E402
from gpbppo.ppo.host import HostPPO  # noqa: E402
from gpbppo.ppo.train import PPO  # noqa: E402
from gpbppo.training import train  # noqa: E402

SMALL_MLP = dict(
    num_envs=4, num_steps=16, num_minibatches=2, num_epochs=2, mlp_features=(16,), head_features=16
)


def test_env_ids_route_to_jax_ports_or_the_host():
    port, params = make_env("deep-sea-treasure-v0")
    assert params is not None and port.observation_shape == (2,)
    spec, none = make_env("deep-sea-treasure-v0", "host")
    assert none is None and spec.observation_shape == (2,) and spec.num_objectives == 2
    assert (spec.observation_low, spec.observation_high) == (
        port.observation_low,
        port.observation_high,
    )
    four, _ = make_env("four-room-v0")
    assert (four.num_actions, four.num_objectives, four.observation_shape) == (4, 3, (14,))
    with pytest.raises(ValueError, match="did you mean 'four-room-v0'"):
        make_env("fourroom-v0")
    with pytest.raises(ValueError, match="no JAX version"):
        make_env("four-room-v0", "jax")
    continuous = host_spec("mo-mountaincarcontinuous-v0")  # a Box action space (issue 19)
    assert continuous.continuous and continuous.action_shape == (1,)
    with pytest.raises(ValueError, match="rollout must be one of"):
        make_env("four-room-v0", "gpu")


def test_host_vector_env_resets_on_the_same_step():
    envs = HostVectorEnv(host_spec("deep-sea-treasure-v0"), 2)
    obs, _ = envs.reset(seed=0)
    np.testing.assert_array_equal(obs, [[0, 0], [0, 0]])
    # env 0 moves down onto the first treasure (episode ends); env 1 moves right
    obs, reward, terminated, truncated, info = envs.step(np.array([1, 3]))
    assert terminated.tolist() == [True, False] and not truncated.any()
    np.testing.assert_allclose(reward, [[0.7, -1.0], [0.0, -1.0]], rtol=1e-6)
    np.testing.assert_array_equal(info["final_obs"], [[1, 0], [0, 1]])
    np.testing.assert_array_equal(obs, [[0, 0], [0, 1]])  # env 0 already in its next episode
    # the next step is a real transition for both (no transition-less reset step)
    obs, reward, *_ = envs.step(np.array([3, 3]))
    np.testing.assert_array_equal(obs, [[0, 1], [0, 2]])
    np.testing.assert_allclose(reward[:, 1], [-1.0, -1.0])
    envs.close()


def test_vector_observations_get_the_mlp_trunk_with_shared_heads():
    config = PPOConfig(env_id="four-room-v0", mlp_features=(32, 16), head_features=8)
    spec, _ = make_env("four-room-v0")
    network = make_network(config, spec)
    assert isinstance(network, MLPActorCritic)
    params = init_params(network, jax.random.PRNGKey(0), spec.observation_shape)
    obs = jnp.zeros((5, 3, 14))
    logits, values = network.apply(params, obs, jnp.full((5, 3, 3), 1 / 3))
    assert logits.shape == (5, 3, 4) and values.shape == (5, 3, 3)
    names = layer_names(network)
    assert sorted(params["params"]) == sorted(names.values())  # 2 trunk layers + 4 head layers
    layer = {role: params["params"][name]["kernel"].shape for role, name in names.items()}
    assert layer["trunk_0"] == (14 + 3, 32)  # obs ++ preference
    assert layer["trunk_1"] == (32, 16)
    assert layer["actor_hidden"] == layer["critic_hidden"] == (16 + 3, 8)  # preference again
    assert layer["actor_output"] == (8, 4) and layer["critic_output"] == (8, 3)
    grid = make_network(PPOConfig(), make_env("gather-2obj")[0])
    assert isinstance(grid, ActorCritic)


def test_mlp_scales_observations_by_the_space_bounds():
    network = MLPActorCritic(2, 2, observation_low=(0.0, 10.0), observation_high=(4.0, 20.0))
    params = init_params(network, jax.random.PRNGKey(1), (2,))
    twin = MLPActorCritic(2, 2, observation_low=(-1.0, -1.0), observation_high=(1.0, 1.0))
    w = jnp.array([0.3, 0.7])
    # (2, 15) in [0,4]x[10,20] is (0, 0) in [-1,1]^2
    np.testing.assert_allclose(
        network.apply(params, jnp.array([2.0, 15.0]), w)[0],
        twin.apply(params, jnp.array([0.0, 0.0]), w)[0],
        rtol=1e-6,
    )


def test_host_path_on_mo_gymnasium_equals_the_jax_port_update_for_update():
    """The learner is one code path: on deterministic Deep Sea Treasure, stepping
    MO-Gymnasium's env on the host gives the same training as the compiled JAX port."""
    jax_ppo = make_trainer(PPOConfig(env_id="deep-sea-treasure-v0", rollout="jax", **SMALL_MLP))
    host_ppo = make_trainer(PPOConfig(env_id="deep-sea-treasure-v0", rollout="host", **SMALL_MLP))
    assert isinstance(host_ppo, HostPPO) and not isinstance(jax_ppo, HostPPO)
    assert host_ppo.env_params is None and jax_ppo.env_params is not None
    a, metrics_a = jax_ppo.run(jax_ppo.init(jax.random.PRNGKey(3)), 3)
    b, metrics_b = host_ppo.run(host_ppo.init(jax.random.PRNGKey(3)), 3)
    host_ppo.close()
    assert set(metrics_a) == set(metrics_b)
    # the host path reports CleanRL's names too, the new ones included
    new = {"charts/episodic_length", "losses/old_approx_kl", "losses/explained_variance"}
    assert new <= set(metrics_b)
    assert float(metrics_a["charts/episodes"].sum()) > 0  # episodes ended inside the rollouts
    for name in metrics_a:
        np.testing.assert_allclose(metrics_a[name], metrics_b[name], rtol=2e-4, atol=1e-5)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_allclose(x, y, rtol=2e-3, atol=2e-5)
    np.testing.assert_array_equal(a.preference, b.preference)


def test_each_trainer_builds_only_its_kind_of_environment():
    """``make_trainer`` picks the class by the environment's kind; neither class swaps in
    the other."""
    host = PPOConfig(env_id="deep-sea-treasure-v0", rollout="host", **SMALL_MLP)
    compiled = host.replace(rollout="jax")
    with pytest.raises(ValueError, match="stepped in host.*make_trainer"):
        PPO.create(host)
    with pytest.raises(ValueError, match="stepped in jax.*make_trainer"):
        HostPPO.create(compiled)
    assert type(PPO.create(compiled)) is PPO and type(HostPPO.create(host)) is HostPPO
    with pytest.raises(ValueError, match="has 3 entries but the environment has 2"):
        make_trainer(host.replace(preference=(0.2, 0.3, 0.5)))


def test_host_runs_train_one_at_a_time_and_outside_one_compiled_function():
    from gpbppo.ppo.train import make_train

    config = PPOConfig(env_id="four-room-v0", **SMALL_MLP)
    ppo = make_trainer(config)
    with pytest.raises(ValueError, match="one at a time"):
        ppo.run_many(ppo.init_many([jax.random.PRNGKey(0)]), 1)
    with pytest.raises(ValueError, match="stepped on the host"):
        make_train(config)


def test_host_run_checkpoints_reload_and_resume(tmp_path):
    config = PPOConfig(env_id="four-room-v0", total_steps=4 * 16 * 4, **SMALL_MLP)
    out = tmp_path / "fr"
    train(config, seed=1, out=out, chunk_updates=2, progress=False)
    policy = load_policy(out)
    assert isinstance(policy.network, MLPActorCritic) and policy.env_kind.is_host
    obs, _ = host_spec("four-room-v0").make().reset(seed=0)
    action = policy.eval(obs, np.array([0.2, 0.3, 0.5]))
    assert isinstance(action, int) and 0 <= action < 4
    with pytest.raises(ValueError, match="one observation"):
        policy.eval(np.stack([obs, obs]), np.array([0.2, 0.3, 0.5]))
    with pytest.raises(ValueError, match="sum to 1"):
        policy.eval(obs, np.array([0.5, 0.6, 0.1]))


class _Interrupt:
    """A tracker that stops training in the second chunk, as a kill would."""

    def log(self, row, step):
        if row["update"] >= 4:
            raise KeyboardInterrupt

    def close(self):
        pass


def test_host_run_resumes_after_an_interruption(tmp_path):
    config = PPOConfig(env_id="four-room-v0", total_steps=4 * 16 * 6, **SMALL_MLP)
    out = tmp_path / "fr"
    with pytest.raises(KeyboardInterrupt):
        train(config, seed=1, out=out, chunk_updates=2, progress=False, trackers=[_Interrupt()])
    assert load_policy(out).meta["update"] == 2  # the second chunk was not saved
    policy = train(None, out=out, chunk_updates=2, progress=False, resume=True)
    assert policy.meta["update"] == 6
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [row["update"] for row in rows] == [1, 2, 3, 4, 5, 6]


def test_jax_evaluation_stops_counting_at_termination():
    """The ports terminate: the JAX evaluation's returns equal MO-Gymnasium's episodes."""
    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.policy import policy_from_params

    config = PPOConfig(env_id="deep-sea-treasure-v0", **SMALL_MLP)
    ppo = make_trainer(config)
    policy = policy_from_params(config, ppo.init(jax.random.PRNGKey(0)).params)
    preferences = equally_spaced_preferences(2, 6)
    jax_results = evaluate(policy, preferences, 1, jax.random.PRNGKey(0), greedy=True)
    host = evaluate_front(policy, preferences, episodes=1, gamma=1.0, progress=False)
    np.testing.assert_allclose(
        jax_results.objective_rewards[:, 0], host.objective_returns, rtol=1e-5
    )


def test_deep_sea_treasure_is_learned_to_its_whole_front():
    """GPB PPO on the JAX port, 2e5 steps (~20 s): one policy recovers the Pareto front
    (MORL-Baselines' protocol on MO-Gymnasium's env). A random policy's front has HV ~0."""
    config = PPOConfig(env_id="deep-sea-treasure-v0", total_steps=200_000, learning_rate=1e-3)
    policy = train(config, seed=0, progress=False)
    preferences = equally_spaced_preferences(2, 32)
    front = evaluate_front(policy, preferences, episodes=1, gamma=0.99, progress=False)
    metrics = front.metrics(reference_point(policy.env_id), known_front(policy.env_id, 0.99))
    assert metrics["eval/hypervolume_fraction"] > 0.9, metrics
    assert metrics["eval/cardinality"] >= 7, metrics
    # the batched protocol equals MORL-Baselines' one-weight-at-a-time agent interface
    one_by_one = evaluate_agent(policy, policy.env_id, preferences[:8], 1, 0.99, progress=False)
    np.testing.assert_allclose(
        one_by_one.discounted_objective_returns, front.discounted_objective_returns[:8], rtol=1e-6
    )


def test_morl_baselines_evaluation_helpers_run_our_policy():
    evaluation = pytest.importorskip("morl_baselines.common.evaluation")
    config = PPOConfig(env_id="deep-sea-treasure-v0", **SMALL_MLP)
    from gpbppo.policy import policy_from_params

    policy = policy_from_params(config, make_trainer(config).init(jax.random.PRNGKey(0)).params)
    env = host_spec("deep-sea-treasure-v0").make()
    w = np.array([0.4, 0.6], np.float32)
    scalar, scalar_disc, vec, vec_disc = evaluation.policy_evaluation_mo(policy, env, w, rep=2)
    ours = evaluate_front(policy, w[None], episodes=2, gamma=policy.gamma, progress=False)
    np.testing.assert_allclose(vec, ours.objective_returns[0], rtol=1e-5)
    np.testing.assert_allclose(vec_disc, ours.discounted_objective_returns[0], rtol=1e-5)
    assert scalar == pytest.approx(float(w @ vec))


def test_reference_points_and_known_fronts():
    np.testing.assert_array_equal(reference_point("deep-sea-treasure-v0"), [0.0, -25.0])
    np.testing.assert_array_equal(reference_point("gather-2obj"), [0.0, 0.0])
    # an id without a stated point: below the worst return the time limit allows
    import mo_gymnasium

    env = mo_gymnasium.make("mo-mountaincar-v0")
    worst = env.unwrapped.reward_space.low * env.spec.max_episode_steps
    assert (reference_point("mo-mountaincar-v0") < np.minimum(worst, 0) + 1e-9).all()
    assert known_front("deep-sea-treasure-v0", 1.0).shape == (10, 2)
    assert known_front("resource-gathering-v0", 0.99) is None  # not a ceiling there
    w = equally_spaced_preferences(3, 10)
    assert w.shape == (10, 3) and np.allclose(w.sum(1), 1) and (w >= 0).all()
    np.testing.assert_array_equal(equally_spaced_weights(3, 10), w)  # MORL-Baselines' name
    with pytest.raises(ValueError, match="at least|>= the number of objectives"):
        equally_spaced_preferences(3, 2)


def test_evaluation_is_reproducible_on_envs_that_use_numpys_global_generator():
    """Minecart draws its mines' ore from NumPy's global generator: seeded per evaluation,
    and the caller's generator state is left as it was."""
    from gpbppo.policy import policy_from_params

    config = PPOConfig(env_id="minecart-v0", **SMALL_MLP)
    policy = policy_from_params(config, make_trainer(config).init(jax.random.PRNGKey(0)).params)
    preferences = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5]], np.float32)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = evaluate_front(policy, preferences, episodes=1, gamma=0.98, seed=5, progress=False)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    np.random.random(10)  # the caller's draws do not change the evaluation
    b = evaluate_front(policy, preferences, episodes=1, gamma=0.98, seed=5, progress=False)
    np.testing.assert_array_equal(a.discounted_objective_returns, b.discounted_objective_returns)
    # the names before issue 16's vocabulary still read the same arrays
    assert a.weights is a.preferences and a.returns is a.objective_returns
    assert a.discounted is a.discounted_objective_returns
