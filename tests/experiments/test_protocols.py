"""The five protocols on untrained policies: files written, shapes and bookkeeping right."""

import jax
import numpy as np
import pytest
from scipy import stats

from gpbppo.evaluation.stats import holm, paired_comparisons
from gpbppo.experiments import protocols
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.preferences import SELECTED_PREFERENCES
from gpbppo.results_io import read_csv, read_json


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
