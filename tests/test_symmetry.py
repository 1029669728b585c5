"""The grid's symmetries (``networks.symmetry``, ``PPOConfig.symmetry``): they map the gathering
dynamics onto themselves, and a network averaged over them is equivariant whatever its
parameters, with the parameters of the network without it."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.gathering import GatheringSpec
from gpbppo.envs.gathering.types import EnvState
from gpbppo.envs.registry import make
from gpbppo.networks import (
    GridMap,
    action_permutation,
    init_params,
    invariant_layout,
    make_network,
)
from gpbppo.networks.symmetry import group
from gpbppo.ppo import PPOConfig

SMALL = dict(conv_features=(8, 8), trunk_features=16, head_features=16)


def _map_state(g: GridMap, state: EnvState, height: int, width: int) -> EnvState:
    row, col = (int(v) for v in state.agent_pos)
    items = np.asarray(g.grid(jnp.asarray(state.items)[..., None]))[..., 0]
    return EnvState(
        agent_pos=jnp.asarray(g.cell(row, col, height, width), jnp.int32),
        items=jnp.asarray(items),
        time=state.time,
    )


def test_the_groups_have_their_sizes_and_distinct_elements():
    x = jnp.arange(4 * 4 * 1.0).reshape(4, 4, 1)
    for name, size in (("none", 1), ("flips", 4), ("dihedral", 8)):
        elements = group(name, 4, 4)
        assert len(elements) == size and elements[0] == GridMap()
        images = {np.asarray(g.grid(x)).tobytes() for g in elements}
        assert len(images) == size  # no two elements map the grid alike
    assert len(group("flips", 3, 5)) == 4
    with pytest.raises(ValueError, match="square grid"):
        group("dihedral", 3, 5)
    with pytest.raises(ValueError, match="must be one of"):
        group("rotations", 4, 4)


@pytest.mark.parametrize("element", group("dihedral", 8, 8))
def test_each_symmetry_maps_every_transition_onto_a_transition(element):
    """``step(g s, p[a]) = g step(s, a)`` with the same reward, for every action of states
    with items next to the agent (so collects happen) and at the border (moves blocked)."""
    env, params = make("gather-2obj")
    permutation = action_permutation(element, env.action_directions)
    assert sorted(permutation.tolist()) == list(range(env.num_actions))
    key = jax.random.PRNGKey(0)
    for reset_key in jax.random.split(jax.random.PRNGKey(1), 6):
        _, state = env.reset(reset_key, params)
        mapped = _map_state(element, state, 8, 8)
        for action in range(env.num_actions):
            _, nxt, reward, _, _ = env.step(key, state, action, params)
            _, mapped_nxt, mapped_reward, _, _ = env.step(
                key, mapped, int(permutation[action]), params
            )
            expected = _map_state(element, nxt, 8, 8)
            np.testing.assert_array_equal(mapped_nxt.agent_pos, expected.agent_pos)
            np.testing.assert_array_equal(mapped_nxt.items, expected.items)
            np.testing.assert_array_equal(mapped_reward, reward)
        # the observation maps as the state does
        np.testing.assert_array_equal(
            env.observe(mapped, params), element.grid(env.observe(state, params))
        )


def test_an_action_set_not_closed_under_a_symmetry_is_refused():
    with pytest.raises(ValueError, match="not closed"):
        action_permutation(GridMap(flip_rows=True), [(-1, 0), (0, 1)])


@pytest.mark.parametrize("symmetry", ["flips", "dihedral"])
def test_the_averaged_network_is_equivariant_with_any_parameters(symmetry):
    env, params = make("gather-2obj", observe_time=True)
    config = dataclasses.replace(
        PPOConfig.from_preset("aligned", env_id="gather-2obj", **SMALL), symmetry=symmetry
    )
    network = make_network(config, env, params)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    keys = jax.random.split(jax.random.PRNGKey(2), 5)
    obs = jnp.stack([env.reset(k, params)[0] for k in keys])
    w = jax.random.dirichlet(jax.random.PRNGKey(3), jnp.ones(2), (5,))
    logits, values = network.apply(variables, obs, w)
    plain = dataclasses.replace(network, symmetry="none")
    plain_logits, _ = plain.apply(variables, obs, w)
    assert float(jnp.abs(plain_logits - logits).max()) > 1e-4  # the average is another function
    for element in group(symmetry, 8, 8):
        permutation = action_permutation(element, env.action_directions)
        mapped_logits, mapped_values = network.apply(variables, element.grid(obs), w)
        np.testing.assert_allclose(mapped_logits[:, permutation], logits, atol=1e-4)
        np.testing.assert_allclose(mapped_values, values, atol=1e-5)
        # the plain network is not equivariant: what the average buys
    assert any(
        float(jnp.abs(plain.apply(variables, g.grid(obs), w)[0][:, p] - plain_logits).max()) > 1e-4
        for g in group(symmetry, 8, 8)[1:]
        for p in [action_permutation(g, env.action_directions)]
    )


def test_the_averaged_network_has_the_plain_networks_parameters():
    env, params = make("gather-2obj", observe_time=True)
    base = PPOConfig.from_preset("aligned", env_id="gather-2obj", **SMALL)
    plain = make_network(base, env, params)
    averaged = make_network(dataclasses.replace(base, symmetry="dihedral"), env, params)
    a = init_params(plain, jax.random.PRNGKey(0), env.observation_shape)
    b = init_params(averaged, jax.random.PRNGKey(0), env.observation_shape)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_symmetry_the_environment_lacks_is_refused():
    dst, dst_params = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="symmetry='flips' maps a grid"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", symmetry="flips"), dst, dst_params)
    spec = GatheringSpec(
        height=4,
        width=4,
        num_objectives=2,
        items_per_objective=1,
        max_steps=10,
        walls=("#...", "....", "....", "...."),
    )
    env, params = make(spec)
    assert not invariant_layout(params.walls, "flips")
    with pytest.raises(ValueError, match="walls are not mapped onto"):
        make_network(PPOConfig(symmetry="flips"), env, params)
    corners = GatheringSpec(
        **{**dataclasses.asdict(spec), "walls": ("#..#", "....", "....", "#..#")}
    )
    env, params = make(corners)
    assert invariant_layout(params.walls, "dihedral")
    make_network(PPOConfig(symmetry="dihedral"), env, params)  # accepted
    with pytest.raises(ValueError, match="config.symmetry must be one of"):
        PPOConfig(symmetry="rotations").validate()
