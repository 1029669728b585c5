"""Training on transitions mapped by the grid's symmetries (``PPOConfig.sample_symmetry``): each
sample's grid and action mapped by its own element, a loss that an equivariant network cannot
tell from the unmapped one, the random stream of runs without it, and the refusals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY

from gpbppo.envs.gathering import GatheringSpec
from gpbppo.envs.registry import make
from gpbppo.networks import action_permutation, group, map_samples
from gpbppo.networks.symmetry import largest_symmetry
from gpbppo.ppo import PPO, PPOConfig


@pytest.fixture(scope="module")
def collected():
    """A trainer mapping by the dihedral group, and one rollout's batch of it."""
    ppo = PPO.create(PPOConfig(**TINY, sample_symmetry="dihedral"))
    runner = ppo.init(jax.random.PRNGKey(2))
    runner, batch, _ = jax.jit(ppo.collect)(runner)
    return ppo, runner, batch


def test_each_sample_is_mapped_by_its_own_element(collected):
    ppo, _, batch = collected
    elements, permutations = ppo.sample_maps
    assert len(elements) == 8 and permutations.shape == (8, ppo.env.num_actions)
    index = jnp.arange(batch.action.shape[0]) % len(elements)
    obs, action = map_samples(batch.obs, batch.action, index, elements, permutations)
    assert obs.shape == batch.obs.shape and action.shape == batch.action.shape
    directions = ppo.env.action_directions
    for b in range(2 * len(elements)):
        g = elements[int(index[b])]
        np.testing.assert_array_equal(np.asarray(obs[b]), np.asarray(g.grid(batch.obs[b])))
        assert int(action[b]) == action_permutation(g, directions)[int(batch.action[b])]
    # the identity (element 0) leaves its samples as they are; the others move some
    np.testing.assert_array_equal(np.asarray(obs[::8]), np.asarray(batch.obs[::8]))
    assert not np.array_equal(np.asarray(obs), np.asarray(batch.obs))


def test_an_equivariant_network_has_the_same_loss_on_the_mapped_batch(collected):
    """Played averaged over the group, the network is equivariant: pi(g a | g s) = pi(a | s)
    and V(g s) = V(s), so mapping grids and actions together changes no term of the loss (a
    grid mapped without its action, or by another element, would)."""
    ppo, runner, batch = collected
    averaged = PPO.create(ppo.config.replace(symmetry="dihedral"))
    mapped = jax.jit(ppo.map_batch)(jax.random.PRNGKey(5), batch)
    loss = jax.jit(averaged.loss)
    plain_total, plain_info = loss(runner.params, batch)
    total, info = loss(runner.params, mapped)
    np.testing.assert_allclose(float(total), float(plain_total), rtol=1e-5, atol=1e-6)
    for name in ("losses/policy_loss", "losses/value_loss", "losses/entropy"):
        np.testing.assert_allclose(float(info[name]), float(plain_info[name]), rtol=1e-5, atol=1e-6)
    # the actions left unmapped: the same grids now score other actions
    grids_only = batch.replace(obs=mapped.obs)
    moved_total, _ = loss(runner.params, grids_only)
    assert not np.isclose(float(moved_total), float(plain_total), rtol=1e-4)


def test_the_epochs_learn_from_mapped_samples_and_without_them_keep_their_stream(collected):
    ppo, runner, batch = collected
    plain = PPO.create(ppo.config.replace(sample_symmetry="none"))
    assert plain.sample_maps is None
    plain_runner, _ = jax.jit(plain.learn)(runner, batch)
    mapped_runner, metrics = jax.jit(ppo.learn)(runner, batch)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(metrics))
    # the runner's key the same either way (the maps draw from a split of each epoch's key),
    # so the next rollout is too ...
    np.testing.assert_array_equal(np.asarray(plain_runner.key), np.asarray(mapped_runner.key))
    # ... and other parameters: the epochs saw other samples
    assert any(
        not np.allclose(a, b)
        for a, b in zip(
            jax.tree.leaves(plain_runner.params), jax.tree.leaves(mapped_runner.params), strict=True
        )
    )


def test_flips_keep_a_rectangle_and_dihedral_needs_a_square():
    assert len(group("flips", 5, 7)) == 4
    with pytest.raises(ValueError, match="needs a square grid"):
        group("dihedral", 5, 7)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"sample_symmetry": "rotations"}, "config.sample_symmetry must be one of"),
        (
            {"env_id": "deep-sea-treasure-v0", "sample_symmetry": "flips"},
            "sample_symmetry='flips' maps a grid and its actions' directions",
        ),
    ],
)
def test_sample_symmetry_refusals(overrides, match):
    with pytest.raises(ValueError, match=match):
        PPO.create(PPOConfig(**{**TINY, **overrides}))


def test_without_it_a_vector_observation_has_no_maps():
    """ "none" asks nothing of the observation: a vector one (no grid to map) trains as before."""
    assert PPO.create(PPOConfig(**{**TINY, "env_id": "deep-sea-treasure-v0"})).sample_maps is None


@pytest.mark.parametrize(
    ("size", "walls", "expected"),
    [
        ((4, 4), None, "dihedral"),
        ((4, 6), None, "flips"),  # a quarter turn makes a rectangle another shape
        ((4, 4), ("#..#", "....", "....", "#..#"), "dihedral"),
        ((4, 6), ("#....#", "......", "......", "#....#"), "flips"),
        ((4, 4), ("....", "#..#", "#..#", "...."), "flips"),  # a transpose moves these walls
        ((4, 4), ("##..", "....", "....", "...."), "none"),  # no mirroring keeps it
    ],
)
def test_the_largest_group_a_layout_keeps(size, walls, expected):
    height, width = size
    spec = GatheringSpec(
        height=height,
        width=width,
        num_objectives=2,
        items_per_objective=1,
        max_steps=10,
        walls=walls,
    )
    assert largest_symmetry(*make(spec)) == expected


@pytest.mark.parametrize(
    ("env_id", "expected", "elements"),
    [("gather-2obj", "dihedral", 8), ("deep-sea-treasure-v0", "none", None)],
)
def test_auto_trains_on_the_largest_group(env_id, expected, elements):
    """ "auto" is what a preset can name for every layout: the open square maps by all eight
    symmetries, a vector observation by none (where "flips" would be refused)."""
    ppo = PPO.create(PPOConfig(**{**TINY, "env_id": env_id, "sample_symmetry": "auto"}))
    assert ppo.config.sample_symmetry == "auto"  # the config (and run.json) keep what was asked
    assert ppo.sample_symmetry == expected
    maps = ppo.sample_maps
    assert (maps is None) if elements is None else len(maps[0]) == elements
