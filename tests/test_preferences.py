"""Simplex validation, training samplers, evaluation grids (docs/spec.md §2), scalarisation and
formatting."""

import jax
import numpy as np
import pytest

from gpbppo.preferences import (
    SELECTED_PREFERENCES,
    evaluation_grid,
    format_preference,
    make_sampler,
    parse_preference,
    scalarize,
    simplex_grid,
    validate_preference,
)


def test_evaluation_grid_counts_and_membership():
    g2, g3 = evaluation_grid(2), evaluation_grid(3)
    assert g2.shape == (101, 2) and g3.shape == (5151, 3)
    for g in (g2, g3):
        assert (g >= 0).all()
        np.testing.assert_allclose(g.sum(1), 1.0, atol=1e-6)
        assert len({tuple(np.round(p, 4)) for p in g}) == len(g)  # distinct
    np.testing.assert_allclose(g2[0], [1, 0])
    np.testing.assert_allclose(g2[-1], [0, 1])
    np.testing.assert_allclose(g2[30], [0.7, 0.3], atol=1e-6)


@pytest.mark.parametrize(
    "k, step, count", [(2, 0.1, 11), (3, 0.1, 66), (3, 0.05, 231), (4, 0.25, 35)]
)
def test_simplex_grid_counts(k, step, count):
    grid = simplex_grid(k, step)
    assert grid.shape == (count, k)
    # every entry is a multiple of the step
    np.testing.assert_allclose(np.round(grid / step) * step, grid, atol=1e-6)


def test_simplex_grid_rejects_bad_step():
    with pytest.raises(ValueError, match="must divide 1"):
        simplex_grid(2, 0.3)


def test_selected_preferences_are_valid():
    for k, prefs in SELECTED_PREFERENCES.items():
        for p in prefs:
            validate_preference(p, k)


@pytest.mark.parametrize(
    "pref, k, message",
    [
        ([0.5, 0.6], 2, "sums to 1.1"),
        ([1.2, -0.2], 2, "negative"),
        ([float("nan"), 1.0], 2, "NaN"),
        ([0.5, 0.5], 3, "has 2 entries but the environment has 3 objectives"),
        ([[0.5, 0.5]], None, "1-D"),
        (["a", "b"], 2, "not a vector of numbers"),
    ],
)
def test_validation_errors_say_what_is_wrong(pref, k, message):
    with pytest.raises(ValueError, match=message):
        validate_preference(pref, k)


def test_no_silent_renormalisation():
    with pytest.raises(ValueError):
        validate_preference([1.0, 1.0], 2)
    np.testing.assert_allclose(validate_preference([0.7, 0.3], 2), [0.7, 0.3])


def test_parse_preference():
    np.testing.assert_allclose(parse_preference("0.7,0.3", 2), [0.7, 0.3])
    np.testing.assert_allclose(parse_preference(" 0.2, 0.3,0.5 "), [0.2, 0.3, 0.5])
    with pytest.raises(ValueError, match="comma-separated"):
        parse_preference("0.7;0.3")


@pytest.mark.parametrize("sampling", ["float", "0.05", "0.1"])
@pytest.mark.parametrize("k", [2, 3])
def test_samplers_stay_on_simplex_and_cover_it(sampling, k):
    sample = make_sampler(sampling, k)
    w = np.asarray(sample(jax.random.PRNGKey(0), (20000,)))
    assert w.shape == (20000, k)
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-5)
    # uniform on the simplex: each marginal has mean 1/K and reaches both ends
    np.testing.assert_allclose(w.mean(0), 1.0 / k, atol=0.01)
    assert (w.max(0) > 0.95).all() and (w.min(0) < 0.05).all()
    if sampling != "float":
        grid = simplex_grid(k, float(sampling))
        seen = {tuple(np.round(p, 4)) for p in w}
        assert seen == {tuple(np.round(p, 4)) for p in grid}  # every grid point drawn
    else:
        # Dirichlet(1) for K=2: w_1 is uniform on [0, 1]
        if k == 2:
            hist, _ = np.histogram(w[:, 0], bins=10, range=(0, 1))
            assert hist.min() > 1700 and hist.max() < 2300


def test_sampler_rejects_unknown_granularity():
    with pytest.raises(ValueError, match="sampling must be one of"):
        make_sampler("0.2", 2)


def test_scalarize_is_the_product_summed_over_the_last_axis():
    """NumPy in, NumPy out; JAX in, JAX out; both bit-identical to ``sum(x * w, -1)`` when
    run eagerly (under jit XLA may fuse the multiply and the add: within an ulp)."""
    rng = np.random.default_rng(0)
    x = (rng.random((64, 5, 3)) * 6).astype(np.float32)
    w = simplex_grid(3, 0.01)[rng.integers(0, 5151, (64, 1))]  # (64, 1, 3): broadcast
    got = scalarize(x, w)
    assert isinstance(got, np.ndarray) and got.shape == (64, 5) and got.dtype == np.float32
    np.testing.assert_array_equal(got, np.sum(x * w, axis=-1))
    on_jax = scalarize(jax.numpy.asarray(x), jax.numpy.asarray(w))
    assert isinstance(on_jax, jax.Array)
    np.testing.assert_array_equal(np.asarray(on_jax), got)
    traced = jax.jit(scalarize)(jax.numpy.asarray(x), jax.numpy.asarray(w))
    np.testing.assert_allclose(np.asarray(traced), got, rtol=1e-6)
    assert scalarize(np.array([2.0, 4.0]), np.array([0.25, 0.75])) == 3.5


def test_format_preference():
    assert format_preference([0.7, 0.3]) == "[0.7,0.3]"
    assert format_preference(np.array([1.0, 0.0], np.float32)) == "[1,0]"
    # float32 entries print as the decimals they stand for, not 0.699999988079071
    assert format_preference(np.float32([0.7, 0.3])) == "[0.7,0.3]"
    assert format_preference([1 / 3, 2 / 3]) == "[0.3333,0.6667]"


def test_corner_mixture_draws_corners_at_its_rate_and_dirichlet_otherwise():
    import jax

    from gpbppo.preferences import make_sampler

    draws = np.asarray(make_sampler("corners:0.3", 3)(jax.random.PRNGKey(0), (20000,)))
    np.testing.assert_allclose(draws.sum(-1), 1.0, atol=1e-5)
    at_corner = draws.max(-1) == 1.0
    assert abs(at_corner.mean() - 0.3) < 0.02
    # each corner about equally often; the others strictly inside the simplex almost surely
    counts = np.bincount(draws[at_corner].argmax(-1), minlength=3)
    assert counts.min() > 0.8 * counts.mean()
    assert (draws[~at_corner].max(-1) < 1.0).all()
    never = np.asarray(make_sampler("corners:0", 2)(jax.random.PRNGKey(1), (1000,)))
    assert (never.max(-1) < 1.0).all()


@pytest.mark.parametrize("bad", ["corners", "corners:", "corners:1.5", "corners:nan", "corner:0.2"])
def test_bad_samplings_are_refused_with_the_grammar(bad):
    from gpbppo.ppo import PPOConfig

    with pytest.raises(ValueError, match="corners:P"):
        PPOConfig(sampling=bad).validate()


def test_a_concentrated_dirichlet_draws_the_inside_of_the_simplex_more_often():
    import jax

    from gpbppo.preferences import make_sampler

    key = jax.random.PRNGKey(0)
    inner = np.asarray(make_sampler("dirichlet:2", 2)(key, (20000,)))
    np.testing.assert_allclose(inner.sum(-1), 1.0, atol=1e-5)
    assert (inner >= 0).all()
    # two objectives: w_1 is Beta(A, A), variance 1 / (4 (2A + 1)): 1/20 at A = 2, 1/12 at 1
    assert abs(inner[:, 0].var() - 1 / 20) < 0.003
    assert abs(inner[:, 0].mean() - 0.5) < 0.01
    uniform = np.asarray(make_sampler("dirichlet:1", 2)(key, (20000,)))
    np.testing.assert_array_equal(uniform, np.asarray(make_sampler("float", 2)(key, (20000,))))
    edges = np.asarray(make_sampler("dirichlet:0.5", 3)(key, (20000,)))
    flat = np.asarray(make_sampler("float", 3)(key, (20000,)))
    assert (edges.max(-1) > 0.9).mean() > 2 * (flat.max(-1) > 0.9).mean()


@pytest.mark.parametrize(
    "bad",
    ["dirichlet", "dirichlet:", "dirichlet:0", "dirichlet:-1", "dirichlet:inf", "dirichlet:x"],
)
def test_bad_concentrations_are_refused_with_the_grammar(bad):
    from gpbppo.ppo import PPOConfig

    with pytest.raises(ValueError, match="dirichlet:A"):
        PPOConfig(sampling=bad).validate()
