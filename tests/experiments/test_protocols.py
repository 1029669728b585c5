"""The five protocols on untrained policies: files written, shapes and bookkeeping right."""

import jax
import numpy as np
import pytest
from scipy import stats

from gpbppo.evaluation.optimum import evaluation_reset_keys, optimum_of_episodes
from gpbppo.evaluation.stats import holm, paired_comparisons
from gpbppo.experiments import protocols
from gpbppo.experiments.report import compare_table
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.preferences import SELECTED_PREFERENCES
from gpbppo.results_io import read_csv, read_json, vector, write_csv


def random_policy(env_id="gather-2obj", seed=0, preference=None):
    config = PPOConfig(env_id=env_id, preference=preference)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(seed), ppo.env.observation_shape)
    return policy_from_params(config, params, {"file": f"random-{seed}"})


@pytest.fixture(scope="module")
def gpb2():
    return random_policy()


def test_front_writes_grid_and_indicators(gpb2, tmp_path):
    summary = protocols.front(gpb2, tmp_path, episodes=4)
    rows = read_csv(tmp_path / "front.csv")
    assert len(rows) == 101 and rows[0]["preference_0"] == 1.0
    meta = read_json(tmp_path / "front.json")
    assert meta["reference_point"] == [0.0, 0.0] and meta["hypervolume"] >= 0
    assert meta["hypervolume"] == summary["hypervolume"] and 1 <= meta["cardinality"] <= 101


def test_front_k3_has_5151_points(tmp_path):
    protocols.front(random_policy("gather-3obj"), tmp_path, episodes=1)
    assert len(read_csv(tmp_path / "front.csv")) == 5151


def test_compare_greedy_plays_every_methods_most_likely_action(gpb2, tmp_path):
    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.experiments.report import write_report

    ppo = random_policy(seed=1, preference=SELECTED_PREFERENCES[2][0])
    results = tmp_path / "results"
    rows = protocols.compare(gpb2, {ppo.config.preference: ppo}, results, episodes=8, greedy=True)
    prefs = np.asarray(SELECTED_PREFERENCES[2], np.float32)
    key = jax.random.PRNGKey(0)
    greedy = evaluate(gpb2, prefs, 8, key, greedy=True).returns.mean(1)
    sampled = evaluate(gpb2, prefs, 8, key).returns.mean(1)
    gpb_rows = [r for r in rows if r["method"] == "gpb"]
    np.testing.assert_allclose([r["return_mean"] for r in gpb_rows], greedy, rtol=1e-6)
    assert not np.allclose(greedy, sampled)  # an untrained policy's mode differs from a draw
    ppo_row = next(r for r in rows if r["method"] == "ppo")
    ppo_greedy = evaluate(ppo, prefs[:1], 8, key, greedy=True).returns.mean()
    assert ppo_row["return_mean"] == pytest.approx(float(ppo_greedy), rel=1e-6)
    assert read_json(results / "compare.json")["greedy"] is True
    report = write_report(tmp_path, "t", "gather-2obj", []).read_text()
    assert "Actions: the most likely one (greedy), for every method." in report
    protocols.compare(gpb2, None, results, episodes=8)
    report = write_report(tmp_path, "t", "gather-2obj", []).read_text()
    assert read_json(results / "compare.json")["greedy"] is False and "(greedy)" not in report


def test_compare_with_baselines(gpb2, tmp_path):
    baselines = {
        p: random_policy(seed=i + 1, preference=p)
        for i, p in enumerate(SELECTED_PREFERENCES[2][:2])
    }
    rows = protocols.compare(gpb2, baselines, tmp_path, episodes=8)
    methods = [(tuple(r["preference"]), r["method"]) for r in rows]
    assert len([m for m in methods if m[1] == "gpb"]) == 10
    assert len([m for m in methods if m[1] == "ppo"]) == 2
    assert rows[0]["ceiling"] == 5.99
    assert (tmp_path / "compare.csv").is_file()
    # each method beside the optimum of the episodes it played: GPB PPO plays the episodes of
    # preference index p, a standard-PPO run those of index 0 (docs/spec.md §4.2)
    env, params, key = gpb2.env, gpb2.env_params, jax.random.PRNGKey(0)
    csv_rows = read_csv(tmp_path / "compare.csv")
    columns = set(csv_rows[0])
    assert {"return_mean", "return_std", "ceiling", "fraction_of_ceiling"} <= columns
    paired = {"optimum_mean", "optimum_std", "fraction_of_optimum", "fraction_of_optimum_se"}
    items = {"items_mean_0", "items_mean_1", "optimum_items_mean_0", "optimum_items_mean_1"}
    assert paired | items <= columns
    gpb_layouts = evaluation_reset_keys(key, 10, 8)
    prefs = np.asarray(SELECTED_PREFERENCES[2], np.float32)
    gpb_optimum = optimum_of_episodes(env, params, gpb_layouts, prefs[:, None]).returns
    for row in csv_rows:
        p = [tuple(w) for w in prefs.tolist()].index(tuple(vector(row, "preference")))
        if row["method"] == "gpb":
            optimum = gpb_optimum[p]
        else:
            optimum = optimum_of_episodes(env, params, gpb_layouts[0], prefs[p]).returns
            # the same layouts as GPB PPO's only at the first preference
            assert (optimum.mean() == pytest.approx(gpb_optimum[p].mean())) == (p == 0)
        assert row["optimum_mean"] == pytest.approx(optimum.mean(), abs=1e-9)
        assert row["fraction_of_optimum"] == pytest.approx(row["return_mean"] / optimum.mean())
        assert 0 <= row["fraction_of_optimum"] <= 1 + 1e-6 and row["fraction_of_optimum_se"] > 0
        assert sum(vector(row, "items_mean")) <= 25  # one item per step at most
    meta = read_json(tmp_path / "compare.json")
    assert set(meta["mean_fraction_of_optimum"]) == {"gpb", "ppo"}
    # the report's table: each method's paired fraction; a file of before the optimum columns
    # still gives the table of the ceilings
    table = compare_table(tmp_path, "gather-2obj")
    assert "GPB / optimum" in table[0] and len(table) == 2 + 10 + 2 + 2
    # the items up to the last item of value, beside the optimal plans' (which end there)
    assert "up to its last item of value" in table[0] and "optimal plans' items" in table[0]
    gpb_first = csv_rows[0]  # [1,0], gpb
    to_gain = vector(gpb_first, "items_to_last_gain_mean")
    assert all(a <= b + 1e-9 for a, b in zip(to_gain, vector(gpb_first, "items_mean"), strict=True))
    cells = table[2].strip("| ").split(" | ")
    assert cells[-2:] == [
        " / ".join(f"{v:.2f}" for v in to_gain),
        " / ".join(f"{v:.2f}" for v in vector(gpb_first, "optimum_items_mean")),
    ]
    ppo = csv_rows[3]  # [0.9,0.1]: gpb then ppo, after the two rows of [1,0]
    assert ppo["method"] == "ppo" and ppo["preference_0"] == pytest.approx(0.9)
    fraction, se = 100 * ppo["fraction_of_optimum"], 100 * ppo["fraction_of_optimum_se"]
    assert table[3].split(" | ")[4] == f"{fraction:.1f} ± {se:.1f}%"
    before = ["preference_0", "preference_1", "method", "episodes", "return_mean"]
    before += ["return_std", "ceiling", "fraction_of_ceiling"]
    write_csv(tmp_path / "compare.csv", [{k: r[k] for k in before} for r in csv_rows])
    old = compare_table(tmp_path, "gather-2obj")
    assert "GPB / ceiling" in old[0] and old[2].startswith("| [1,0] | 5.99 | 5.99 | 5.98 |")


def test_granularity_statistics(tmp_path):
    models = {"float": random_policy(seed=0), "0.05": random_policy(seed=1)}
    summary = protocols.granularity(models, tmp_path, episodes=4)
    assert summary["descriptives"]["float"]["N"] == 101
    (row,) = summary["comparisons"]
    assert row["A"] == "float" and row["p_holm"] == row["p_value"]
    assert len(read_csv(tmp_path / "granularity.csv")) == 202


def test_paired_comparison_matches_scipy_and_holm_matches_statsmodels():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(5.5, 0.1, 101), rng.normal(5.52, 0.1, 101), rng.normal(5.5, 0.1, 101)
    rows = paired_comparisons({"a": a, "b": b, "c": c})
    reference = stats.ttest_rel(a, b)
    assert rows[0]["t"] == pytest.approx(reference.statistic)
    assert rows[0]["p_value"] == pytest.approx(reference.pvalue)
    ci = stats.t.interval(0.95, 100, loc=(a - b).mean(), scale=stats.sem(a - b))
    assert (rows[0]["ci_low"], rows[0]["ci_high"]) == pytest.approx(ci)
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    p = [r["p_value"] for r in rows]
    np.testing.assert_allclose(holm(p), multitest.multipletests(p, method="holm")[1])


def test_time_shift_gpb_and_switching_ppo(gpb2, tmp_path):
    baselines = {
        p: random_policy(seed=i + 1, preference=p) for i, p in enumerate(SELECTED_PREFERENCES[2])
    }
    rows = protocols.time_shift(gpb2, baselines, tmp_path, episodes=4)
    # 3 periods x 3 sequences x 2 methods x 30 steps
    assert len(rows) == 3 * 3 * 2 * 30
    first = [r for r in rows if r["period"] == 6 and r["sequence"] == 0 and r["method"] == "gpb"]
    changes = [
        r["step"]
        for a, r in zip(first, first[1:], strict=False)
        if a["preference"] != r["preference"]
    ]
    assert changes == [7, 13, 19, 25]  # the preference changes every 6 steps
    assert read_json(tmp_path / "time_shift.json")["horizon"] == 30


def test_region_shift_table(gpb2, tmp_path):
    rows = protocols.region_shift(gpb2, tmp_path, lookaheads=(1, 5), episodes=8)
    assert [r["L"] for r in rows] == [1, 5]
    assert rows[0]["distinct_preferences"] == 2
    assert 2 <= rows[1]["distinct_preferences"] <= 26
    assert {"region0_ratio", "region1_objective", "transitions"} <= set(rows[0])


def test_compare_with_rollout_improvement_improves_every_methods_greedy_play(gpb2, tmp_path):
    """``rollout_improvement``: every method plays its greedy policy improved by one step of
    rollout (``evaluate(..., rollout_improvement=True)``'s episodes), never below its greedy
    play on the same layouts; compare.json and the report say so."""
    from gpbppo.evaluation.rollout import evaluate
    from gpbppo.experiments.report import write_report

    ppo = random_policy(seed=1, preference=SELECTED_PREFERENCES[2][0])
    results = tmp_path / "results"
    rows = protocols.compare(
        gpb2, {ppo.config.preference: ppo}, results, episodes=2, rollout_improvement=True
    )
    prefs = np.asarray(SELECTED_PREFERENCES[2], np.float32)
    key = jax.random.PRNGKey(0)
    improved = evaluate(gpb2, prefs, 2, key, rollout_improvement=True).returns.mean(1)
    greedy = evaluate(gpb2, prefs, 2, key, greedy=True).returns.mean(1)
    gpb_rows = [r for r in rows if r["method"] == "gpb"]
    np.testing.assert_allclose([r["return_mean"] for r in gpb_rows], improved, rtol=1e-6)
    assert np.all(improved >= greedy - 1e-6) and np.any(improved > greedy + 1e-3)
    ppo_row = next(r for r in rows if r["method"] == "ppo")
    ppo_improved = evaluate(ppo, prefs[:1], 2, key, rollout_improvement=True).returns.mean()
    assert ppo_row["return_mean"] == pytest.approx(float(ppo_improved), rel=1e-6)
    assert read_json(results / "compare.json")["rollout_improvement"] is True
    report = write_report(tmp_path, "t", "gather-2obj", []).read_text()
    assert "improved by one step of rollout" in report and "(greedy)" not in report
