"""``gpbppo.evaluation.regret``: each step's regret against the exact optimum is >= 0, an
episode's regrets sum to its gap, an optimal plan has none, and a known mistake is found at its
step with its cost."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
from conftest import load_script, reading_policy, scene

import gpbppo
from gpbppo.evaluation.optimum import optimum_of_episodes
from gpbppo.evaluation.regret import regrets_of_policy, step_regrets, values_to_go
from gpbppo.evaluation.rollout import evaluate


def _walk(env, params, state, actions):
    """Step one state through ``actions (T,)``: the agent's cells ``(T, 2)``, items ``(T, H,
    W)`` before each step and the reward vectors ``(T, K)``."""
    positions, items, rewards = [], [], []
    key = jax.random.PRNGKey(0)
    for action in actions:
        positions.append(np.asarray(state.agent_pos))
        items.append(np.asarray(state.items))
        _, state, reward, _, _ = env.step(key, state, jnp.asarray(action, jnp.int32), params)
        rewards.append(np.asarray(reward))
    return np.stack(positions), np.stack(items), np.stack(rewards)


def test_regrets_are_nonnegative_and_sum_to_each_random_walks_gap():
    env, params = gpbppo.make("gather-2obj")
    w = np.array([0.7, 0.3])
    horizon = int(params.max_steps)
    rng = np.random.default_rng(0)
    walks, starts = [], []
    for e in range(12):
        _, state = env.reset(jax.random.PRNGKey(e), params)
        starts.append(state)
        walks.append(_walk(env, params, state, rng.integers(0, 8, horizon)))
    agent_pos, items, rewards = (np.stack(x) for x in zip(*walks, strict=True))
    values = values_to_go(np.asarray(params.walls), agent_pos, items, w, horizon)
    regrets = step_regrets(values, rewards, w)
    assert regrets.shape == (12, horizon)
    assert regrets.min() > -1e-9
    returns = rewards.sum(1) @ w
    np.testing.assert_allclose(regrets.sum(1), values[:, 0] - returns, atol=1e-9)
    # V*(s_0, T) is the episode's exact optimum
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *starts)
    optimum = optimum_of_episodes(env, params, stacked, w).returns
    np.testing.assert_allclose(values[:, 0], optimum, atol=1e-9)
    assert regrets.sum() > 1.0  # random walks give much away


def test_an_optimal_plan_gives_nothing_away_at_any_step():
    env, params = gpbppo.make("gather-2obj")
    w = np.array([0.5, 0.5])
    horizon = int(params.max_steps)
    walks = []
    for e in range(6):
        _, state = env.reset(jax.random.PRNGKey(100 + e), params)
        plan = optimum_of_episodes(env, params, jax.tree.map(lambda x: x[None], state), w)
        actions = np.where(plan.actions[0] < 0, 0, plan.actions[0])  # after the plan: anything
        walks.append(_walk(env, params, state, actions))
    agent_pos, items, rewards = (np.stack(x) for x in zip(*walks, strict=True))
    values = values_to_go(np.asarray(params.walls), agent_pos, items, w, horizon)
    np.testing.assert_allclose(step_regrets(values, rewards, w), 0.0, atol=1e-9)


def test_a_wasted_step_is_charged_at_its_step_with_the_item_it_costs():
    # a corridor: A at column 0, items of objective 1 at columns 2 and 4, four steps. Right,
    # right (collect), right, right (collect) is optimal; a first step left (into the border,
    # nowhere) leaves three steps, enough for the first item only: that step costs one item.
    env, params, state = scene("A.1.1", max_steps=4)
    w = np.array([1.0, 0.0])
    right, collect_right, left = 3, 7, 2
    agent_pos, items, rewards = _walk(env, params, state, [left, right, collect_right, right])
    values = values_to_go(np.asarray(params.walls), agent_pos[None], items[None], w, 4)
    regrets = step_regrets(values, rewards[None], w)[0]
    np.testing.assert_allclose(regrets, [1.0, 0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(values[0], [2.0, 1.0, 1.0, 0.0, 0.0], atol=1e-9)


def test_regrets_of_a_policy_play_the_episodes_evaluate_plays():
    policy = reading_policy()
    key = jax.random.PRNGKey(0)
    prefs = np.array([[1.0, 0.0], [0.7, 0.3]], np.float32)
    results = evaluate(policy, prefs, 40, key)
    for index, w in enumerate(prefs):
        found = regrets_of_policy(policy, w, 40, key, index=index)
        played = results.objective_rewards[index] @ w.astype(np.float64)
        np.testing.assert_allclose(found.returns, played, atol=1e-5)
        np.testing.assert_allclose(found.regrets.sum(1), found.optimum - found.returns, atol=1e-5)
        summary = found.summary()
        assert abs(sum(summary["gap_share_by_span"]) - 1.0) < 1e-9
        assert summary["span_steps"] == [7, 6, 6, 6]
        assert 0.0 <= summary["optimal_episodes"] < 1.0
        assert summary["fraction_of_optimum"] == found.returns.mean() / found.optimum.mean()


def test_the_script_prints_a_row_per_model_and_preference(tmp_path, capsys, monkeypatch):
    module = load_script("step_regret")
    monkeypatch.setattr(module, "load_policy", lambda path: reading_policy())
    path = "reading"
    figure = tmp_path / "regret.png"
    argv = ["step_regret.py", path, "--episodes", "8", "--preference", "1,0"]
    monkeypatch.setattr(sys, "argv", [*argv, "--figure", str(figure)])
    module.main()
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith(f"| {path}")]
    assert len(rows) == 1 and rows[0].startswith(f"| {path} | [1,0] |")
    assert figure.stat().st_size > 0
