"""``gpbppo.experiments.imitation``: the optimal actions satisfy the Bellman equation of the
exact optimum, a hand-made corridor has the one optimal action worked out by hand, the loss
charges only mass off the optimal actions, cloning fits its labels, and the DAgger script runs
end to end."""

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_NET, load_script, scene

import gpbppo
from gpbppo.evaluation.optimum import optimal_plans, preference_weights
from gpbppo.experiments.imitation import (
    CROSS_ENTROPY,
    REGRET,
    Demonstrations,
    action_regrets,
    action_values,
    clone,
    dagger,
    demonstrations,
    imitation_loss,
    measure,
    optimal_actions,
    score,
    successors,
)
from gpbppo.networks import init_params, make_network
from gpbppo.policy import load_policy
from gpbppo.ppo.config import PPOConfig

LEFT, RIGHT, COLLECT_LEFT, COLLECT_RIGHT = 2, 3, 6, 7


def _states(env, params, n, seed):
    """``n`` states of gather-2obj a few random steps after reset, leaves ``(n, ...)``, and
    their steps to go ``(n,)``."""
    rng = np.random.default_rng(seed)
    states, left = [], []
    key = jax.random.PRNGKey(0)
    for e in range(n):
        _, state = env.reset(jax.random.PRNGKey(seed * 1000 + e), params)
        for _ in range(int(rng.integers(0, 10))):
            action = jnp.asarray(rng.integers(0, 8), jnp.int32)
            _, state, _, _, _ = env.step(key, state, action, params)
        states.append(state)
        left.append(int(params.max_steps) - int(state.time))
    return jax.tree.map(lambda *x: jnp.stack(x), *states), np.array(left)


def test_the_best_action_value_of_a_state_is_its_optimum_and_the_plan_starts_with_one():
    env, params = gpbppo.make("gather-2obj")
    states, left = _states(env, params, 24, seed=1)
    w = np.tile([0.7, 0.3], (24, 1))
    next_pos, next_items, rewards = (np.asarray(x) for x in successors(env, params, states))
    assert next_pos.shape == (24, 8, 2) and rewards.shape == (24, 8, 2)
    walls = np.asarray(params.walls)
    values = action_values(walls, next_pos, next_items, rewards, w, left)
    optimal = optimal_actions(values)
    items = np.asarray(states.items)
    for h in np.unique(left):  # V*(s, h) = max_a w . r + V*(s', h - 1)
        rows = np.flatnonzero(left == h)
        weights = preference_weights(items[rows], w[0])
        plans = optimal_plans(walls, np.asarray(states.agent_pos)[rows], items[rows], weights, h)
        np.testing.assert_allclose(values[rows].max(1), plans.returns, atol=1e-9)
        for row, first in zip(rows, plans.actions[:, 0], strict=True):
            assert first < 0 or optimal[row, first]  # -1: nothing of value left in reach
    assert optimal.any(1).all()
    assert (~optimal).any()  # random states have actions that give something away


def test_a_corridor_has_one_optimal_action_worked_out_by_hand():
    # "1A.2": objective 1's item left of the agent, objective 2's two cells right of it. With
    # four steps only collect-left first gets both (0.7 + 0.3); any other first step leaves
    # one of them out of reach, and a no-op (up, down, the move left into the item) 0.7 too.
    env, params, state = scene("1A.2", max_steps=4)
    w = np.array([[0.7, 0.3]])
    states = jax.tree.map(lambda x: x[None], state)
    found = [np.asarray(x) for x in successors(env, params, states)]
    walls = np.asarray(params.walls)
    values = action_values(walls, *found, w, np.array([4]))[0]
    assert values[COLLECT_LEFT] == pytest.approx(1.0)
    others = np.delete(values, COLLECT_LEFT)
    np.testing.assert_allclose(others, 0.7, atol=1e-9)
    assert optimal_actions(values[None])[0].tolist() == [a == COLLECT_LEFT for a in range(8)]
    regrets = action_regrets(values[None])[0]  # each other first step gives 0.3 away
    np.testing.assert_allclose(regrets, [0.3 * (a != COLLECT_LEFT) for a in range(8)], atol=1e-9)
    # with one step to go, the only item within reach is the one to collect at once
    values = action_values(walls, *found, w, np.array([1]))[0]
    assert np.flatnonzero(optimal_actions(values[None])[0]).tolist() == [COLLECT_LEFT]


class _Logits:
    """A stand-in network whose logits are its parameters."""

    @staticmethod
    def apply(params, observations, preferences):
        return params, None


def test_the_cross_entropy_charges_only_the_mass_off_the_optimal_actions():
    regrets = jnp.array([[0.0, 0.0, 1.0, 0.1]] * 2)
    obs = prefs = jnp.zeros((2, 1))

    def loss(logits):
        return imitation_loss(_Logits, logits, obs, prefs, regrets, CROSS_ENTROPY)

    on_one = jnp.array([[20.0, 0.0, 0.0, 0.0], [0.0, 20.0, 0.0, 0.0]])  # either optimal one
    value, accuracy = loss(on_one)
    assert float(value) < 1e-7 and float(accuracy) == 1.0
    split = jnp.array([[20.0, 20.0, 0.0, 0.0]] * 2)  # ties cost nothing, however split
    assert float(loss(split)[0]) < 1e-7
    assert float(loss(jnp.zeros((2, 4)))[0]) == pytest.approx(np.log(2.0))
    # a mistake costs the same, whatever it gives away
    cheap, dear = jnp.array([[0.0, 0.0, 0.0, 20.0]] * 2), jnp.array([[0.0, 0.0, 20.0, 0.0]] * 2)
    assert float(loss(cheap)[0]) == pytest.approx(float(loss(dear)[0]), rel=1e-4)
    assert float(loss(dear)[0]) > 19.0 and float(loss(dear)[1]) == 0.0


def test_the_regret_loss_is_the_expected_regret_of_the_policys_action():
    regrets = jnp.array([[0.0, 0.0, 1.0, 0.1]] * 2)
    obs = prefs = jnp.zeros((2, 1))

    def loss(logits):
        return float(imitation_loss(_Logits, logits, obs, prefs, regrets, REGRET)[0])

    assert loss(jnp.array([[20.0, 20.0, 0.0, 0.0]] * 2)) < 1e-7
    assert loss(jnp.zeros((2, 4))) == pytest.approx(1.1 / 4)
    # a mistake costs what it gives away
    assert loss(jnp.array([[0.0, 0.0, 0.0, 30.0]] * 2)) == pytest.approx(0.1, rel=1e-4)
    assert loss(jnp.array([[0.0, 0.0, 30.0, 0.0]] * 2)) == pytest.approx(1.0, rel=1e-4)
    with pytest.raises(ValueError, match="loss must be one of"):
        imitation_loss(_Logits, jnp.zeros((2, 4)), obs, prefs, regrets, "hinge")


def _small_config():
    # a logit per action: without the egocentric view a network with one per direction learns to
    # collect what is next to it slowly (tests/ppo/test_learning.py), and these tests are about
    # the cloning's mechanics, at a few epochs
    return PPOConfig.from_preset(
        "aligned", env_id="gather-2obj", egocentric=False, direction_logits=False, **SMALL_NET
    )


def test_cloning_fits_the_labels_of_the_states_it_was_given():
    config = _small_config()
    env, params = gpbppo.make("gather-2obj", observe_time=True)
    network = make_network(config, env)
    net_params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    prefs = np.tile(np.array([[0.7, 0.3]], np.float32), (16, 1))
    data = demonstrations(
        network, net_params, env, params, prefs, jax.random.split(jax.random.PRNGKey(1), 16)
    )
    assert isinstance(data, Demonstrations) and len(data) == 16 * int(params.max_steps)
    assert len(data + data) == 2 * len(data)
    assert (data.regrets >= 0).all() and data.optimal.any(1).all()
    batch = (data.observations, data.preferences, data.regrets)
    for loss in (REGRET, CROSS_ENTROPY):
        before = imitation_loss(network, net_params, *batch, loss)
        trained, fit = clone(network, net_params, data, 40, 64, 3e-3, jax.random.PRNGKey(2), loss)
        after = imitation_loss(network, trained, *batch, loss)
        assert float(after[0]) < (0.5 if loss == CROSS_ENTROPY else 0.7) * float(before[0]), loss
        assert float(after[1]) > float(before[1]) + 0.15, loss
        assert fit["accuracy"] == pytest.approx(float(after[1]), abs=0.1)
        # measured without training: the whole set's figures, in batches of any size
        measured = measure(network, trained, data, loss, batch_size=150)
        assert measured["accuracy"] == pytest.approx(float(after[1]), abs=1e-6)
        assert measured["loss"] == pytest.approx(float(after[0]), rel=1e-5)


def test_imitation_refuses_an_environment_without_an_exact_optimum():
    config = PPOConfig(env_id="deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="gathering grid"):
        dagger(config, 1, 1, 1, np.array([[1.0, 0.0]]))


def test_the_script_prints_a_row_per_round_and_writes_them(tmp_path, capsys, monkeypatch):
    module = load_script("imitation_ceiling")
    out = tmp_path / "ceiling.json"
    net = ["--set", "egocentric=false", "--set", "conv_features=[8]"]
    net += ["--set", "trunk_features=16", "--set", "head_features=16"]
    argv = ["imitation_ceiling.py", *net, "--rounds", "2", "--episodes", "8", "--epochs", "1"]
    argv += ["--preference", "0.7,0.3", "--eval-episodes", "10", "--out", str(out)]
    argv += ["--loss", "cross_entropy", "--save", str(tmp_path / "net.npz")]
    monkeypatch.setattr(sys, "argv", argv)
    module.main()
    printed = capsys.readouterr().out
    assert sum(ln.startswith("| 1 |") or ln.startswith("| 2 |") for ln in printed.splitlines()) == 2
    rounds = json.loads(out.read_text())["rounds"]
    assert [r["states"] for r in rounds] == [200, 400]
    assert all(0.0 <= r["unseen_accuracy"] <= 1.0 for r in rounds)
    for r in rounds:
        for kind in ("sampled", "greedy"):
            assert 0.0 < r[kind][0]["fraction_of_optimum"] <= 1.0
    # the network it wrote reloads as a policy and plays the episodes it was scored on
    policy = load_policy(tmp_path / "net.npz")
    assert policy.config.trunk_features == 16 and not policy.config.egocentric
    again = score(policy, np.array([[0.7, 0.3]], np.float32), 10)[0]["fraction_of_optimum"]
    assert again == pytest.approx(rounds[-1]["sampled"][0]["fraction_of_optimum"])
    # --init starts from it: round 0 scores it as it was written
    out = tmp_path / "again.json"
    argv = ["imitation_ceiling.py", "--init", str(tmp_path / "net.npz"), "--rounds", "1"]
    argv += ["--episodes", "8", "--epochs", "1", "--preference", "0.7,0.3"]
    monkeypatch.setattr(sys, "argv", [*argv, "--eval-episodes", "10", "--out", str(out)])
    module.main()
    assert "| 0 | 0 | - | - |" in capsys.readouterr().out
    first = json.loads(out.read_text())["rounds"][0]
    assert first["sampled"][0]["fraction_of_optimum"] == pytest.approx(again)
