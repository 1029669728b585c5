"""The PyTorch reference peer (benchmarks/peers): its NumPy env matches GatheringEnv exactly,
and (when torch is installed) its network matches the JAX network given the same weights."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gpbppo
from gpbppo.envs.gathering import EnvState
from gpbppo.ppo.losses import gae

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "peers"))
from numpy_gathering import NumpyGathering  # noqa: E402

WALLED_2OBJ = (
    "........",
    "..#.....",
    "..#..##.",
    "........",
    ".....#..",
    "#.......",
    "...##...",
    "........",
)
VARIANTS = [
    ("gather-2obj", {}),
    ("gather-3obj", {}),
    ("gather-2obj", {"walls": WALLED_2OBJ}),
]
VARIANT_IDS = ["gather-2obj", "gather-3obj", "gather-2obj-walls"]


def random_states(rng, walls, num_objectives, max_steps, n, density):
    """``n`` random states: agent on a free cell, items of random types on other free cells."""
    h, w = walls.shape
    free = ~walls.reshape(-1)
    scores = rng.random((n, h * w))
    scores[:, ~free] = -1.0
    order = np.argsort(-scores, axis=1)
    agent = order[:, 0]
    items = np.zeros((n, h * w), np.int32)
    count = int(free.sum() * density)
    cells = order[:, 1 : 1 + count]
    items[np.arange(n)[:, None], cells] = rng.integers(1, num_objectives + 1, (n, count))
    items[rng.random((n, h * w)) < 0.3] = 0  # vary the number of items per state
    items[:, ~free] = 0
    pos = np.stack([agent // w, agent % w], 1).astype(np.int32)
    time = rng.integers(0, max_steps, n).astype(np.int32)
    time[::10] = max_steps - 1  # some states truncate on this step
    return pos, items.reshape(n, h, w), time


@pytest.mark.parametrize("env_id, overrides", VARIANTS, ids=VARIANT_IDS)
def test_step_matches_jax_env_on_random_states_and_every_action(env_id, overrides):
    env, params = gpbppo.make(env_id, **overrides)
    walls = np.asarray(params.walls)
    rng = np.random.default_rng(0)
    num_states = 150
    pos, items, time = random_states(
        rng, walls, env.num_objectives, int(params.max_steps), num_states, density=0.5
    )
    # every state with every action
    pos, items, time = (np.repeat(x, 8, axis=0) for x in (pos, items, time))
    actions = np.tile(np.arange(8), num_states)
    n = len(actions)

    peer = NumpyGathering(env_id, n, seed=0, **overrides)
    obs0 = peer.set_state(pos, items, time)
    obs, reward, terminated, truncated = peer.step_no_reset(actions)

    state = EnvState(agent_pos=jnp.asarray(pos), items=jnp.asarray(items), time=jnp.asarray(time))
    observe = jax.vmap(env.observe, in_axes=(0, None))
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))
    j_obs, j_state, j_reward, j_term, j_trunc = step(
        jax.random.PRNGKey(0), state, jnp.asarray(actions), params
    )
    np.testing.assert_array_equal(obs0, np.asarray(observe(state, params)))
    np.testing.assert_array_equal(obs, np.asarray(j_obs))
    np.testing.assert_array_equal(reward, np.asarray(j_reward))
    np.testing.assert_array_equal(terminated, np.asarray(j_term))
    np.testing.assert_array_equal(truncated, np.asarray(j_trunc))
    got = peer.get_state()
    np.testing.assert_array_equal(got["agent_pos"], np.asarray(j_state.agent_pos))
    np.testing.assert_array_equal(got["items"], np.asarray(j_state.items))
    np.testing.assert_array_equal(got["time"], np.asarray(j_state.time))
    assert obs.dtype == np.float32 and reward.dtype == np.float32
    assert obs.shape == (n, *env.observation_shape) and reward.shape == (n, env.num_objectives)
    # the sample exercised every outcome: moves, blocked moves, collections of every objective
    assert (got["agent_pos"] != pos).any(1).mean() > 0.2
    assert (reward.sum(0) > 10).all()
    assert truncated.any() and not truncated.all()


@pytest.mark.parametrize("env_id, overrides", VARIANTS, ids=VARIANT_IDS)
def test_multi_step_trajectories_match_jax_env(env_id, overrides):
    env, params = gpbppo.make(env_id, **overrides)
    n = 64
    peer = NumpyGathering(env_id, n, seed=1, **overrides)
    peer.reset()
    s = peer.get_state()
    state = EnvState(*(jnp.asarray(s[k]) for k in ("agent_pos", "items", "time")))
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))
    rng = np.random.default_rng(1)
    for _ in range(int(params.max_steps)):
        actions = rng.integers(0, 8, n)
        obs, reward, _, truncated = peer.step_no_reset(actions)
        j_obs, state, j_reward, _, j_trunc = step(
            jax.random.PRNGKey(0), state, jnp.asarray(actions), params
        )
        np.testing.assert_array_equal(obs, np.asarray(j_obs))
        np.testing.assert_array_equal(reward, np.asarray(j_reward))
        np.testing.assert_array_equal(truncated, np.asarray(j_trunc))
    assert truncated.all()


@pytest.mark.parametrize("env_id, overrides", VARIANTS, ids=VARIANT_IDS)
def test_reset_places_agent_and_items_on_distinct_free_cells(env_id, overrides):
    env, params = gpbppo.make(env_id, **overrides)
    walls = np.asarray(params.walls)
    n = 2000
    peer = NumpyGathering(env_id, n, seed=3, **overrides)
    obs = peer.reset()
    s = peer.get_state()
    items, pos = s["items"], s["agent_pos"]
    for k in range(1, env.num_objectives + 1):
        assert ((items == k).sum((1, 2)) == env.items_per_objective).all()
    assert ((items > 0) <= env.num_objectives).all()
    assert not (items[:, walls] > 0).any()
    assert not walls[pos[:, 0], pos[:, 1]].any()
    assert (items[np.arange(n), pos[:, 0], pos[:, 1]] == 0).all()  # agent not on an item
    assert (s["time"] == 0).all()
    # uniform placement: every free cell hosts the agent and each item type sometimes
    agent_hits = np.zeros(walls.shape, int)
    np.add.at(agent_hits, (pos[:, 0], pos[:, 1]), 1)
    assert (agent_hits[~walls] > 0).all()
    expected = n / (~walls).sum()
    assert abs(agent_hits[~walls].mean() - expected) < 1e-9
    assert agent_hits[~walls].max() < 2 * expected
    for k in range(1, env.num_objectives + 1):
        assert ((items == k).sum(0)[~walls] > 0).all()
    # the observation layers describe that state
    np.testing.assert_array_equal(obs[..., 0], np.broadcast_to(~walls, (n, *walls.shape)))
    assert (obs[..., 1].sum((1, 2)) == 1).all()
    assert (obs[np.arange(n), pos[:, 0], pos[:, 1], 1] == 1).all()
    for k in range(env.num_objectives):
        np.testing.assert_array_equal(obs[..., 2 + k], items == k + 1)
    # different seeds, different layouts; the same seed, the same layouts
    again = NumpyGathering(env_id, n, seed=3, **overrides)
    np.testing.assert_array_equal(again.reset(), obs)
    other = NumpyGathering(env_id, n, seed=4, **overrides)
    assert not np.array_equal(other.reset(), obs)


def test_auto_reset_where_the_episode_ends():
    env_id = "gather-2obj"
    n = 32
    peer = NumpyGathering(env_id, n, seed=5)
    twin = NumpyGathering(env_id, n, seed=6)  # stepped without reset: the expected final obs
    peer.reset()
    s = peer.get_state()
    time = np.where(np.arange(n) % 2 == 0, peer.max_steps - 1, 3).astype(np.int32)
    peer.set_state(s["agent_pos"], s["items"], time)
    twin.set_state(s["agent_pos"], s["items"], time)
    actions = np.random.default_rng(0).integers(0, 8, n)

    obs, reward, terminated, truncated, final_obs = peer.step(actions)
    t_obs, t_reward, _, t_trunc = twin.step_no_reset(actions)
    done = np.arange(n) % 2 == 0
    np.testing.assert_array_equal(truncated, done)
    assert not terminated.any()
    np.testing.assert_array_equal(final_obs, t_obs)
    np.testing.assert_array_equal(reward, t_reward)
    np.testing.assert_array_equal(obs[~done], final_obs[~done])  # still running: unchanged
    np.testing.assert_array_equal(obs, peer.observe())
    after = peer.get_state()
    np.testing.assert_array_equal(after["time"], np.where(done, 0, 4))
    # reset envs hold a fresh full layout
    for k in (1, 2):
        assert ((after["items"][done] == k).sum((1, 2)) == 6).all()
    assert not np.array_equal(obs[done], final_obs[done])

    # a whole episode from reset: truncates exactly at max_steps, every env at once
    peer.reset()
    for t in range(1, peer.max_steps + 1):
        _, _, _, truncated, _ = peer.step(np.zeros(n, int))
        assert truncated.all() == (t == peer.max_steps) and truncated.any() == truncated.all()
    assert (peer.get_state()["time"] == 0).all()


# ------------------------------------------------------------------------ torch peer
@pytest.fixture(scope="module")
def torch_ppo():
    torch = pytest.importorskip("torch")
    import torch_ppo

    # one thread: on a busy 2-core machine torch's 2 OpenMP threads run ~20x slower
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield torch_ppo
    torch.set_num_threads(threads)


@pytest.mark.parametrize("env_id", ["gather-2obj", "gather-3obj"])
def test_torch_network_matches_jax_network_with_the_same_weights(torch_ppo, env_id):
    import torch

    from gpbppo.networks import ActorCritic

    envs = NumpyGathering(env_id, 24, seed=0)
    k = envs.num_objectives
    network = ActorCritic(num_actions=envs.num_actions, num_objectives=k)
    # random values of the flax parameter shapes (biases too, so every copy is checked)
    shapes = jax.eval_shape(
        network.init,
        jax.random.PRNGKey(0),
        jnp.zeros((1, *envs.observation_shape)),
        jnp.zeros((1, k)),
    )
    rng = np.random.default_rng(2)
    params = jax.tree.map(
        lambda x: (rng.standard_normal(x.shape) / np.sqrt(x.shape[0])).astype(np.float32), shapes
    )

    n = envs.num_envs
    obs = envs.reset()
    obs[: n // 2] = envs.step(np.random.default_rng(0).integers(0, 8, n))[0][: n // 2]
    w = np.random.default_rng(1).dirichlet(np.ones(envs.num_objectives), n).astype(np.float32)

    logits, values = network.apply(params, jnp.asarray(obs), jnp.asarray(w))
    agent = torch_ppo.Agent(envs.observation_shape, envs.num_objectives, envs.num_actions)
    torch_ppo.load_flax_params(agent, params)
    with torch.no_grad():
        t_logits, t_values = agent(torch.from_numpy(obs), torch.from_numpy(w))
    np.testing.assert_allclose(t_logits.numpy(), np.asarray(logits), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(t_values.numpy(), np.asarray(values), rtol=1e-4, atol=1e-4)
    assert np.abs(np.asarray(logits)).max() > 0.1  # not trivially small outputs


def test_torch_ppo_update_runs_and_its_gae_matches_the_library(torch_ppo):
    import torch

    config = torch_ppo.Config(env_id="gather-2obj", total_steps=100_000)
    trainer = torch_ppo.Trainer(config, seed=0)
    # record the observation every step reached, to check the bootstrap against the library
    finals = []
    env_step = trainer.envs.step

    def recording_step(actions):
        out = env_step(actions)
        finals.append(out[4])
        return out

    trainer.envs.step = recording_step
    trainer.rollout()
    assert trainer.dones.sum() == config.num_envs  # one episode end inside 32 steps (T=25)
    advantages, targets = trainer.advantages()
    with torch.no_grad():
        final_obs = torch.from_numpy(np.stack(finals)).reshape(-1, *trainer.envs.observation_shape)
        next_values = trainer.agent.get_value(final_obs, trainer.prefs.reshape(-1, trainer.k))
    next_values = next_values.reshape(trainer.values.shape).numpy()
    j_adv, j_targets = gae(
        jnp.asarray(trainer.rewards.numpy()),
        jnp.asarray(trainer.values.numpy()),
        jnp.asarray(next_values),
        jnp.zeros(trainer.dones.shape, bool),
        jnp.asarray(trainer.dones.numpy() > 0),
        config.gamma,
        config.gae_lambda,
    )
    np.testing.assert_allclose(advantages.numpy(), np.asarray(j_adv), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(targets.numpy(), np.asarray(j_targets), rtol=1e-4, atol=1e-5)

    before = [p.detach().clone() for p in trainer.agent.parameters()]
    metrics = trainer.update()
    assert all(np.isfinite(v) for v in metrics.values()), metrics
    changed = [
        not torch.equal(a, b) for a, b in zip(before, trainer.agent.parameters(), strict=True)
    ]
    assert all(changed)
    assert trainer.optimizer_steps == config.num_epochs * config.num_minibatches
    assert trainer.updates == 1
    returns = torch_ppo.evaluate(trainer.agent, "gather-2obj", [[1.0, 0.0], [0.5, 0.5]], 8)
    assert returns.shape == (2, 8) and np.isfinite(returns).all()
