"""Preference inference from demonstrations and aligning several experts (gpbppo.alignment).

The policies here are built by hand so that the answer is known: a *preference-reading*
policy whose logits are ``beta * w`` on the first ``K`` actions (whatever the observation),
so ``pi(a | s, w)`` identifies ``w`` exactly and its maximum-likelihood estimate converges to
the demonstrator's preference.
"""

import json

import jax
import numpy as np
import pytest
from conftest import SMALL_NET, reading_policy  # noqa: E402

from gpbppo.alignment.align import (
    Front,
    align,
    combine,
    describe_alignment,
    load_experts,
    make_expert,
)
from gpbppo.alignment.demos import (
    Demonstrations,
    load_demonstrations,
    policy_observations,
    record_demonstrations,
    save_demonstrations,
    validate_demonstrations,
)
from gpbppo.alignment.infer import (
    episode_log_likelihoods,
    infer_preference,
    preference_error,
    refine_candidates,
    summarise,
)
from gpbppo.experiments.inference import _add_utility_ratios, inference
from gpbppo.experiments.report import write_report
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.preferences import simplex_grid
from gpbppo.results_io import read_csv, read_json


@pytest.fixture(scope="module")
def reader2():
    return reading_policy()


@pytest.fixture(scope="module")
def reader3():
    return reading_policy("gather-3obj")


# ----------------------------------------------------------------------- demonstrations
def test_reading_policy_logits_are_beta_w(reader2):
    obs, _ = reader2.env.reset(jax.random.PRNGKey(0), reader2.env_params)
    logits = np.asarray(reader2.logits(obs, [0.3, 0.7]))
    np.testing.assert_allclose(logits, [1.8, 4.2, 0, 0, 0, 0, 0, 0], atol=1e-5)


def test_record_greedy_actions_are_the_policys_argmax(reader2):
    random2 = reading_policy(beta=0.0, seed=3)  # all-equal logits would be a weak check
    policy = policy_from_params(
        random2.config,
        init_params(random2.network, jax.random.PRNGKey(7), random2.env.observation_shape),
    )
    demos = record_demonstrations(policy, [0.6, 0.4], 3, jax.random.PRNGKey(1), greedy=True)
    assert demos.observations.shape == (3, 25, 8, 8, 4)
    assert demos.mask.all() and demos.num_transitions == 75
    expected = np.argmax(np.asarray(policy.logits(demos.observations, [0.6, 0.4])), -1)
    np.testing.assert_array_equal(demos.actions, expected)
    np.testing.assert_allclose(demos.preference, [0.6, 0.4])
    # one agent per observation; items never reappear within an episode
    assert (demos.observations[..., 1].sum((-1, -2)) == 1).all()
    items = demos.observations[..., 2:].sum((-1, -2, -3))
    assert (np.diff(items, axis=1) <= 0).all()


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_demonstrations_round_trip(reader2, tmp_path, suffix):
    demos = record_demonstrations(reader2, [0.3, 0.7], 2, jax.random.PRNGKey(0))
    demos = Demonstrations(
        demos.env_id, demos.observations, demos.actions, demos.mask.copy(), demos.preference
    )
    demos.mask[1, 20:] = False  # a shorter second episode
    path = save_demonstrations(tmp_path / f"d{suffix}", demos)
    back = load_demonstrations(path)
    assert back.env_id == "gather-2obj-v0"
    np.testing.assert_array_equal(back.observations, demos.observations)
    np.testing.assert_array_equal(back.actions, demos.actions)
    np.testing.assert_array_equal(back.mask, demos.mask)
    np.testing.assert_allclose(back.preference, [0.3, 0.7])
    assert back.num_transitions == 45


def _fields(demos):
    return dict(
        env_id="gather-2obj",
        observations=demos.observations,
        actions=demos.actions,
        mask=None,
        preference=None,
    )


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(env_id="gather-9obj"), "unknown environment"),
        (dict(observations=np.zeros((2, 25, 8, 8, 5))), "expected \\(episodes, steps, 8, 8, 4\\)"),
        (dict(actions=np.zeros((2, 24), int)), "actions have shape"),
        (dict(actions=np.full((2, 25), 8)), "must lie in \\[0, 8\\)"),
        (dict(actions=np.full((2, 25), 0.5)), "must be integers"),
        (dict(mask=np.ones((2, 3), bool)), "mask has shape"),
        (dict(mask=np.zeros((2, 25), bool)), "at least one valid step"),
        (dict(preference=[0.5, 0.6]), "sums to"),
    ],
)
def test_demonstrations_validation(reader2, change, message):
    demos = record_demonstrations(reader2, [0.5, 0.5], 2, jax.random.PRNGKey(0))
    fields = {**_fields(demos), **change}
    with pytest.raises(ValueError, match=message):
        validate_demonstrations(**fields)


def test_demonstrations_non_binary_observations(reader2):
    demos = record_demonstrations(reader2, [0.5, 0.5], 1, jax.random.PRNGKey(0))
    fields = _fields(demos)
    fields["observations"] = demos.observations * 0.5
    with pytest.raises(ValueError, match="binary"):
        validate_demonstrations(**fields)


def test_load_demonstrations_errors(tmp_path):
    with pytest.raises(ValueError, match="must end in"):
        load_demonstrations(tmp_path / "d.csv")
    with pytest.raises(ValueError, match="does not exist"):
        load_demonstrations(tmp_path / "missing.npz")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json is not valid JSON"):
        load_demonstrations(tmp_path / "bad.json")
    (tmp_path / "few.json").write_text(json.dumps({"env_id": "gather-2obj"}))
    with pytest.raises(ValueError, match="missing field"):
        load_demonstrations(tmp_path / "few.json")
    (tmp_path / "extra.json").write_text(
        json.dumps({"env_id": "gather-2obj", "observations": [], "actions": [], "reward": 1})
    )
    with pytest.raises(ValueError, match="unknown field"):
        load_demonstrations(tmp_path / "extra.json")


# -------------------------------------------------------------------------- inference
def test_log_likelihood_table_matches_direct_computation(reader2):
    demos = record_demonstrations(reader2, [0.3, 0.7], 3, jax.random.PRNGKey(2))
    demos.mask[2, 10:] = False
    grid = np.array([[1.0, 0.0], [0.3, 0.7], [0.55, 0.45]], np.float32)
    table = episode_log_likelihoods(reader2, demos, grid, batch_transitions=100)  # chunked
    for j, w in enumerate(grid):
        logp = jax.nn.log_softmax(np.asarray(reader2.logits(demos.observations, w)))
        taken = np.take_along_axis(np.asarray(logp), demos.actions[..., None], -1)[..., 0]
        np.testing.assert_allclose(table[:, j], (taken * demos.mask).sum(1), rtol=1e-5)


def test_demonstrations_of_a_time_observing_policy_hold_the_environments_layers():
    """The file holds the environment's observation (2 + K layers) whichever policy made it;
    the inference shows a time-observing policy its time-to-go plane at each step, as it saw
    it while acting."""
    config = PPOConfig(env_id="gather-2obj", observe_time=True, **SMALL_NET)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(4), ppo.env.observation_shape)
    policy = policy_from_params(config, params, {"file": "random-time"})
    demos = record_demonstrations(policy, [0.6, 0.4], 2, jax.random.PRNGKey(5))
    assert demos.observations.shape == (2, 25, 8, 8, 4)
    seen = policy_observations(policy, demos.observations)
    steps_left = (25 - np.arange(25)) / 25
    np.testing.assert_allclose(
        seen[..., -1], np.broadcast_to(steps_left[None, :, None, None], seen.shape[:-1]), rtol=1e-6
    )
    grid = np.array([[0.6, 0.4], [0.1, 0.9]], np.float32)
    table = episode_log_likelihoods(policy, demos, grid)
    blind = np.concatenate([demos.observations, np.zeros_like(demos.observations[..., :1])], -1)
    for j, w in enumerate(grid):
        for observations, close in ((seen, True), (blind, False)):
            logp = jax.nn.log_softmax(np.asarray(policy.logits(observations, w)))
            taken = np.take_along_axis(np.asarray(logp), demos.actions[..., None], -1)[..., 0]
            assert np.allclose(table[:, j], taken.sum(1), rtol=1e-5) == close
    assert policy_observations(reading_policy(), demos.observations) is demos.observations


def test_inference_recovers_the_demonstrators_preference(reader2):
    truth = np.array([0.3, 0.7])
    demos = record_demonstrations(reader2, truth, 40, jax.random.PRNGKey(3))
    est = infer_preference(reader2, demos)
    assert len(est.grid) == 101
    assert preference_error(est.preference, truth) <= 0.03
    assert abs(est.posterior.sum() - 1) < 1e-9
    assert est.std[0] < 0.05 and abs(est.mean[0] - 0.3) < 0.05
    assert preference_error(est.preference, truth) <= est.credible_radius + 0.02
    # more evidence, less uncertainty
    few = infer_preference(reader2, demos.subset([0]))
    assert few.std[0] > est.std[0] and few.credible_size > est.credible_size


def test_coarse_to_fine_finds_the_full_grid_maximum(reader3):
    truth = np.array([0.2, 0.5, 0.3])
    demos = record_demonstrations(reader3, truth, 3, jax.random.PRNGKey(4))
    full = infer_preference(reader3, demos, coarse_step=None)
    fast = infer_preference(reader3, demos)  # auto: coarse 0.05 for K=3
    assert len(full.grid) == 5151 and len(fast.grid) < 1500
    np.testing.assert_allclose(fast.preference, full.preference)
    np.testing.assert_allclose(fast.mean, full.mean, atol=0.02)
    np.testing.assert_allclose(fast.std, full.std, atol=0.02)
    assert preference_error(full.preference, truth) <= 0.1
    with pytest.raises(ValueError, match="multiple of grid_step"):
        infer_preference(reader3, demos, grid_step=0.02, coarse_step=0.05)


def test_inference_rejects_demonstrations_of_another_environment(reader2, reader3):
    demos = record_demonstrations(reader3, [0.2, 0.5, 0.3], 1, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="gather-3obj.*gather-2obj"):
        infer_preference(reader2, demos)


def test_summarise_posterior_and_credible_set():
    grid = simplex_grid(2, 0.25)  # [1,0], [.75,.25], [.5,.5], [.25,.75], [0,1]
    ll = np.log([0.05, 0.7, 0.2, 0.05, 0.0 + 1e-12])
    est = summarise(grid, ll, 1, 10)
    np.testing.assert_allclose(est.posterior, [0.05, 0.7, 0.2, 0.05, 1e-12], atol=1e-9)
    np.testing.assert_allclose(est.preference, [0.75, 0.25])
    assert est.credible_size == 3  # 0.7 + 0.2 + 0.05 >= 0.9
    assert est.credible_radius == pytest.approx(0.25)
    # a candidate standing for 10 grid points carries 10 times the mass of its likelihood
    weighted = summarise(grid[:2], np.log([0.4, 0.6]), 1, 10, cell_weights=[1, 10])
    np.testing.assert_allclose(weighted.posterior, [0.4 / 6.4, 6 / 6.4])
    assert weighted.credible_size == 10  # the second alone holds 94%


def test_refine_candidates_cover_the_best_coarse_cells():
    coarse = simplex_grid(3, 0.05)
    ll = -np.abs(coarse - [0.2, 0.5, 0.3]).sum(1) * 100
    fine = refine_candidates(coarse, ll, 0.05, 0.01, keep=1)
    assert np.abs(fine - [0.2, 0.5, 0.3]).max(1).max() <= 0.05 + 1e-6
    assert any(np.allclose(f, [0.23, 0.5, 0.27]) for f in fine)
    assert len(fine) == 91  # the hexagon of fine points within one coarse cell


# -------------------------------------------------------------------------- alignment
def test_combine_mean_and_maxmin(reader2):
    a = make_expert(reader2, "a", [1.0, 0.0], importance=3.0)
    b = make_expert(reader2, "b", [0.0, 1.0])
    np.testing.assert_allclose(combine([a, b], "mean"), [0.75, 0.25])
    # a front where objective 1 is cheap: following w gives F(w) = (2 w1, w2)
    prefs = simplex_grid(2, 0.01)
    front = Front(prefs, prefs * [2.0, 1.0])
    w = combine([a, b], "maxmin", front)
    # min(2 w1, w2) is largest at w1 = 1/3, the nearest grid points 0.33 and 0.34
    assert w[0] == pytest.approx(0.33, abs=0.011)
    with pytest.raises(ValueError, match="needs the policy's front"):
        combine([a, b], "maxmin")
    with pytest.raises(ValueError, match="rule must be"):
        combine([a, b], "median")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(preference=[0.5, 0.4]), "sums to"),
        (dict(importance=0), "importance must be positive"),
        (dict(steps=[10, 5]), "0 <= start < stop <= 25"),
        (dict(steps=[0, 26]), "0 <= start < stop <= 25"),
        (dict(region=2), "region must be in 0..1"),
        (dict(steps=[0, 5], region=0), "either 'steps' or 'region'"),
    ],
)
def test_expert_validation(reader2, kwargs, message):
    args = {"preference": [0.5, 0.5], **kwargs}
    with pytest.raises(ValueError, match=message):
        make_expert(reader2, "x", **args)


def test_time_scoped_alignment_builds_the_schedule(reader2):
    experts = [
        make_expert(reader2, "early", [1.0, 0.0], steps=[0, 10]),
        make_expert(reader2, "late", [0.0, 1.0], steps=[10, 25]),
        make_expert(reader2, "all", [0.5, 0.5]),
    ]
    result = align(reader2, experts, "mean", episodes=20)
    assert result.kind == "time" and result.preferences.shape == (25, 2)
    np.testing.assert_allclose(result.preferences[:10], [[0.75, 0.25]] * 10)
    np.testing.assert_allclose(result.preferences[10:], [[0.25, 0.75]] * 15)
    rows = {r["name"]: r for r in result.experts}
    assert rows["early"]["scope"] == "steps 0-9"
    for r in rows.values():
        assert np.isfinite(r["return_mean"]) and r["solo_mean"] >= 0
    assert "steps 0-9: [0.75,0.25], steps 10-24: [0.25,0.75]" in describe_alignment(result)[0]


def test_alignment_returns_follow_the_scope(reader2):
    """With one expert scoped to the whole horizon, its return is the episode's return at
    its preference, and equal to its solo return (the same preference, the same keys)."""
    only = make_expert(reader2, "only", [0.3, 0.7], steps=[0, 25])
    result = align(reader2, [only], "mean", episodes=30)
    row = result.experts[0]
    assert row["return_mean"] == pytest.approx(row["solo_mean"])
    assert row["ratio"] == pytest.approx(1.0)
    half = make_expert(reader2, "half", [0.3, 0.7], steps=[0, 12])
    part = align(reader2, [half], "mean", episodes=30).experts[0]
    assert part["return_mean"] <= row["return_mean"] + 1e-6


def test_region_scoped_alignment(reader2):
    experts = [
        make_expert(reader2, "west", [1.0, 0.0], region=0),
        make_expert(reader2, "east", [0.0, 1.0], region=1),
    ]
    result = align(reader2, experts, "mean", episodes=10)
    assert result.kind == "region"
    np.testing.assert_allclose(result.preferences, [[1.0, 0.0], [0.0, 1.0]])
    assert [r["scope"] for r in result.experts] == ["region 0", "region 1"]
    with pytest.raises(ValueError, match="cannot be mixed"):
        align(reader2, [*experts, make_expert(reader2, "t", [0.5, 0.5], steps=[0, 5])])


def test_single_preference_alignment_with_maxmin(reader2):
    experts = [make_expert(reader2, "a", [0.9, 0.1]), make_expert(reader2, "b", [0.2, 0.8])]
    prefs = simplex_grid(2, 0.01)
    front = Front(prefs, prefs * [2.0, 1.0])
    result = align(reader2, experts, "maxmin", episodes=10, front=front)
    assert result.kind == "single"
    np.testing.assert_allclose(result.preferences, combine(experts, "maxmin", front))
    with pytest.raises(ValueError, match="front_episodes must be >= 1"):
        align(reader2, experts, "maxmin", episodes=10, front_episodes=0)


def test_load_experts_with_demonstrations(reader2, tmp_path):
    demos = record_demonstrations(reader2, [0.3, 0.7], 20, jax.random.PRNGKey(5))
    save_demonstrations(tmp_path / "demos" / "b.npz", demos)
    spec = {
        "experts": [
            {"name": "a", "preference": [1, 0], "importance": 2},
            {"name": "b", "demos": "demos/b.npz", "steps": [5, 20]},
        ]
    }
    (tmp_path / "experts.json").write_text(json.dumps(spec))
    a, b = load_experts(tmp_path / "experts.json", reader2)
    assert a.importance == 2.0 and a.inferred is None
    assert b.inferred is not None and b.steps == (5, 20)
    assert preference_error(b.preference, [0.3, 0.7]) <= 0.05


def test_load_experts_reads_the_old_weight_field_as_importance(reader2, tmp_path):
    spec = {"experts": [{"name": "a", "preference": [1, 0], "weight": 2}]}
    (tmp_path / "experts.json").write_text(json.dumps(spec))
    (a,) = load_experts(tmp_path / "experts.json", reader2)
    assert a.importance == 2.0


@pytest.mark.parametrize(
    "content, message",
    [
        ("[1, 2]", "expected"),
        ('{"experts": []}', "at least one expert"),
        ('{"experts": [{"name": "a"}]}', "exactly one of 'preference' or 'demos'"),
        ('{"experts": [{"preference": [1, 0], "colour": "red"}]}', "unknown field"),
        ('{"experts": [{"preference": [1, 0], "weight": 1, "importance": 2}]}', "old name"),
        ("{oops", "not valid JSON"),
    ],
)
def test_load_experts_errors(reader2, tmp_path, content, message):
    (tmp_path / "e.json").write_text(content)
    with pytest.raises(ValueError, match=message):
        load_experts(tmp_path / "e.json", reader2)


# ------------------------------------------------------------------ evaluation protocol
def test_inference_protocol_writes_table_and_report(reader2, tmp_path):
    experts = {(0.3, 0.7): reader2, (0.8, 0.2): reading_policy(beta=3.0, seed=1)}
    rows = inference(reader2, experts, tmp_path / "results", counts=(1, 20), episodes=20)
    assert len(rows) == 2 * 2 * 2  # sources x preferences x counts
    table = read_csv(tmp_path / "results" / "inference.csv")
    assert {r["source"] for r in table} == {"gpb", "ppo"}
    by = {(r["source"], r["preference_0"], r["demos"]): r for r in table}
    for source in ("gpb", "ppo"):
        one, many = by[(source, 0.3, 1)], by[(source, 0.3, 20)]
        assert one["blocks"] == 10 and many["blocks"] == 1
        assert many["error_mean"] <= 0.05
        assert one["error_mean"] >= many["error_mean"]
        assert many["utility_ratio"] is not None and np.isfinite(many["utility_ratio"])
    summary = read_json(tmp_path / "results" / "inference.json")
    assert summary["counts"] == [1, 20] and summary["coarse_step"] is None
    report = write_report(tmp_path, "t", "gather-2obj", []).read_text()
    assert "Inferring an expert's preference" in report
    assert (tmp_path / "figures" / "inference.png").exists()
    with pytest.raises(ValueError, match="every count"):
        inference(reader2, experts, tmp_path, counts=(30,), episodes=20)


def test_utility_ratio_is_one_when_the_estimate_is_the_truth():
    """Rows are matched to their own estimates: each row's estimates equal its truth."""
    config = PPOConfig(env_id="gather-2obj", **SMALL_NET)
    network = PPO.create(config).network
    policy = policy_from_params(config, init_params(network, jax.random.PRNGKey(2), (8, 8, 4)))
    rows = [{}, {}]
    estimates = [
        (np.array([0.3, 0.7], np.float32), np.array([[0.3, 0.7]] * 3, np.float32)),
        (np.array([1.0, 0.0], np.float32), np.array([[1.0, 0.0]] * 2, np.float32)),
    ]
    _add_utility_ratios(policy, rows, estimates, 50, jax.random.PRNGKey(0))
    for row in rows:  # a random policy collects some items of every kind
        assert row["utility_ratio"] == pytest.approx(1.0)
