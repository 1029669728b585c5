"""Self-attention over the grid's cells (``PPOConfig.attention_layers``,
``networks.CellAttention``): where it attends, how it starts, and what it refuses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.registry import make
from gpbppo.networks import (
    CellAttention,
    GridAttention,
    egocentric_view,
    init_params,
    layer_names,
    make_network,
    recentre,
    relative_offsets,
    uncentre,
)
from gpbppo.ppo import PPOConfig

SMALL = dict(conv_features=(8, 8), trunk_features=16, head_features=16)


def _perturbed(variables, scale=0.3, seed=0):
    """``variables`` with every leaf moved by Gaussian noise, so the zero-initialised output
    layers no longer hide what the block computes."""
    leaves, tree = jax.tree_util.tree_flatten(variables)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(leaves))
    moved = [
        leaf + scale * jax.random.normal(k, leaf.shape)
        for leaf, k in zip(leaves, keys, strict=True)
    ]
    return jax.tree_util.tree_unflatten(tree, moved)


def test_relative_offsets_index_each_pair_by_its_offset():
    height, width = 3, 4
    index = relative_offsets(height, width)
    assert index.shape == (12, 12)
    for i in range(12):
        for j in range(12):
            d_row, d_col = divmod(int(index[i, j]), 2 * width - 1)
            assert d_row - (height - 1) == j // width - i // width
            assert d_col - (width - 1) == j % width - i % width
    # every cell is at offset (0, 0) from itself: the table's centre
    assert set(np.diag(index)) == {(height - 1) * (2 * width - 1) + width - 1}


def test_a_block_starts_as_the_identity_and_relates_far_cells_in_one_layer():
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 5, 8))
    block = CellAttention(heads=4)
    variables = block.init(jax.random.PRNGKey(1), x)
    np.testing.assert_array_equal(block.apply(variables, x), x)
    moved = _perturbed(variables)
    # one corner changed (not by a constant: the layer norm removes a shift of all features)
    far = x.at[:, 0, 0].add(jax.random.normal(jax.random.PRNGKey(2), (8,)))
    delta = np.abs(np.asarray(block.apply(moved, far) - block.apply(moved, x)))
    assert delta[:, 4, 4].max() > 1e-3  # the opposite corner sees it: a 3x3 conv cannot
    with pytest.raises(ValueError, match="heads dividing"):
        CellAttention(heads=3).init(jax.random.PRNGKey(1), x)


def test_the_offset_bias_makes_attention_depend_on_where_cells_are():
    """Without the bias the block is equivariant to any permutation of the cells (here: the
    rows flipped); with it, what a cell takes from another depends on their offset."""
    block = CellAttention(heads=2)
    x = jax.random.normal(jax.random.PRNGKey(0), (1, 5, 6, 4))
    variables = _perturbed(block.init(jax.random.PRNGKey(1), x), seed=2)
    unbiased = jax.tree_util.tree_map(lambda a: a, variables)
    unbiased["params"]["offset_bias"] = jnp.zeros_like(variables["params"]["offset_bias"])
    flipped = x[:, ::-1]
    np.testing.assert_allclose(
        block.apply(unbiased, flipped)[:, ::-1], block.apply(unbiased, x), atol=1e-5
    )
    difference = block.apply(variables, flipped)[:, ::-1] - block.apply(variables, x)
    assert np.abs(np.asarray(difference)).max() > 1e-3


def test_uncentre_reads_the_grid_back_out_of_its_egocentric_view():
    env, params = make("gather-3obj")
    keys = jax.random.split(jax.random.PRNGKey(4), 6)
    obs = jax.vmap(lambda k: env.reset(k, params)[0])(keys)
    agent = obs[..., env.agent_channel]
    view = recentre(obs, agent)
    np.testing.assert_array_equal(view, egocentric_view(obs, env.agent_channel))
    np.testing.assert_array_equal(uncentre(view, agent), obs)


@pytest.mark.parametrize("egocentric", [False, True])
def test_attention_starts_as_the_network_without_it_and_keeps_its_layer_names(egocentric):
    env, params = make("gather-2obj")
    obs, _ = env.reset(jax.random.PRNGKey(3), params)
    config = PPOConfig(egocentric=egocentric, mask_no_ops=True, **SMALL)
    plain = make_network(config, env)
    attending = make_network(config.replace(attention_layers=2, attention_heads=2), env)
    key = jax.random.PRNGKey(0)
    base, variables = (init_params(n, key, env.observation_shape) for n in (plain, attending))
    assert {n for n in variables["params"] if n not in base["params"]} == {"attention"}
    assert set(variables["params"]["attention"]) == {"block_0", "block_1"}
    for name in layer_names(attending).values():
        np.testing.assert_array_equal(
            variables["params"][name]["kernel"], base["params"][name]["kernel"]
        )
    w = jnp.array([[0.7, 0.3]])
    for a, b in zip(
        attending.apply(variables, obs[None], w), plain.apply(base, obs[None], w), strict=True
    ):
        np.testing.assert_allclose(a, b, atol=1e-6)
    moved = {
        "params": {**variables["params"], "attention": _perturbed(variables["params"]["attention"])}
    }
    logits = attending.apply(moved, obs[None], w)[0]
    assert np.abs(np.asarray(logits - plain.apply(base, obs[None], w)[0])).max() > 1e-4


def test_over_the_egocentric_view_attention_leaves_the_cells_beyond_the_border_out():
    """Given the agent's plane, the blocks attend over the grid's own cells of the view: the
    cells beyond the border keep their features, and what they hold cannot reach the others."""
    env, params = make("gather-2obj")
    obs, _ = env.reset(jax.random.PRNGKey(5), params)
    agent = obs[None, ..., env.agent_channel]
    attention = GridAttention(layers=2, heads=2)
    features = jax.random.normal(jax.random.PRNGKey(1), (1, 15, 15, 8))
    variables = _perturbed(attention.init(jax.random.PRNGKey(0), features, agent))
    out = np.asarray(attention.apply(variables, features, agent))
    inside = np.asarray(recentre(jnp.ones((1, 8, 8, 1)), agent))[..., 0] > 0
    assert inside.sum() == 64
    np.testing.assert_array_equal(out[~inside], np.asarray(features)[~inside])
    assert np.abs(out - np.asarray(features))[inside].max() > 1e-3
    beyond = features + jnp.asarray(~inside)[..., None] * 5.0  # only the cells outside change
    added = np.asarray(attention.apply(variables, beyond, agent) - beyond)
    np.testing.assert_allclose(added, out - np.asarray(features), atol=1e-5)
    # the grid's own cells through the blocks directly: the same as through the view
    grid = uncentre(features, agent)
    np.testing.assert_allclose(
        np.asarray(uncentre(jnp.asarray(out), agent)),
        np.asarray(attention.apply(variables, grid)),
        atol=1e-5,
    )


def test_attention_is_refused_where_it_cannot_apply():
    with pytest.raises(ValueError, match="attention_layers must be an integer >= 0"):
        PPOConfig(attention_layers=-1).validate()
    with pytest.raises(ValueError, match="attention_heads=3 must divide"):
        PPOConfig(attention_layers=1, attention_heads=3).validate()
    with pytest.raises(ValueError, match="attention_heads must be a positive integer"):
        PPOConfig(attention_heads=0).validate()
    PPOConfig(attention_heads=3).validate()  # no blocks: the heads are not used
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="attends over a grid's cells"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", attention_layers=1), dst)
