"""How the preference enters the grid network (``PPOConfig.preference_input``): the thesis'
constant planes, a plane of item values, item planes scaled by it, and FiLM by it on top of any
of these (``PPOConfig.film``); and how the network sees the grid
(``PPOConfig.egocentric``, ``PPOConfig.space_to_depth``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.envs.registry import make
from gpbppo.networks import (
    direction_groups,
    egocentric_view,
    init_params,
    item_values,
    layer_names,
    make_network,
    mask_logits,
    no_op_actions,
    scale_items,
    space_to_depth,
)
from gpbppo.ppo import PPOConfig

SMALL = dict(conv_features=(8, 8), trunk_features=16, head_features=16)


def _network(preference_input, env_id="gather-2obj", film=False):
    env, params = make(env_id)
    config = PPOConfig(env_id=env_id, preference_input=preference_input, film=film, **SMALL)
    network = make_network(config, env)
    obs, _ = env.reset(jax.random.PRNGKey(3), params)
    return env, network, obs


def test_item_values_plane_is_the_scalarised_item_of_each_cell():
    env, _, obs = _network("weighted", "gather-3obj")
    w = jnp.array([0.2, 0.5, 0.3])
    plane = np.asarray(item_values(obs, w, env.item_channels))[..., 0]
    items = np.asarray(obs[..., 2:5])  # one plane per objective
    expected = (items * np.asarray(w)).sum(-1)
    np.testing.assert_allclose(plane, expected, rtol=1e-6)
    values = np.unique(plane)
    assert np.isclose(values[:, None], [0.0, 0.2, 0.5, 0.3], atol=1e-6).any(1).all()


def test_weighted_network_sees_one_more_input_plane():
    env, network, obs = _network("weighted")
    params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    kernel = params["params"]["Conv3x3_0"]["kernel"]
    assert kernel.shape[2] == env.observation_shape[-1] + env.num_objectives + 1
    # the value plane makes the output depend on how w weighs the items, not only on w's planes
    logits, values = network.apply(params, obs[None], jnp.array([[0.9, 0.1]]))
    assert logits.shape == (1, 8) and values.shape == (1, 2)


def test_scale_items_multiplies_each_item_plane_by_its_weight_and_nothing_else():
    env, _, obs = _network("scaled", "gather-3obj")
    w = jnp.array([0.2, 0.0, 0.8])
    scaled = np.asarray(scale_items(obs[None], w[None], env.item_channels))[0]
    first, stop = env.item_channels
    raw = np.asarray(obs)
    np.testing.assert_array_equal(scaled[..., :first], raw[..., :first])
    np.testing.assert_array_equal(scaled[..., stop:], raw[..., stop:])
    np.testing.assert_allclose(scaled[..., first:stop], raw[..., first:stop] * np.asarray(w))
    assert raw[..., first + 1].any() and not scaled[..., first + 1].any()


def test_scaled_network_does_not_see_the_items_of_an_objective_of_weight_zero():
    env, network, obs = _network("scaled")
    params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    first, _ = env.item_channels
    without = obs.at[..., first + 1].set(0.0)  # objective 2's items gone (cells stay free)
    assert bool(obs[..., first + 1].any())
    both = jnp.stack([obs, without])
    corner = network.apply(params, both, jnp.array([[1.0, 0.0]] * 2))
    # the same logits (up to the rounding of two rows of one batched convolution)
    np.testing.assert_allclose(corner[0][0], corner[0][1], atol=1e-7)
    inner = network.apply(params, both, jnp.array([[0.5, 0.5]] * 2))
    assert np.abs(inner[0][0] - inner[0][1]).max() > 1e-4
    # the planes network sees them at any preference: the shortcut "scaled" removes
    _, planes, _ = _network("planes")
    base = init_params(planes, jax.random.PRNGKey(0), env.observation_shape)
    logits, _ = planes.apply(base, both, jnp.array([[1.0, 0.0]] * 2))
    assert np.abs(logits[0] - logits[1]).max() > 1e-4


@pytest.mark.parametrize("preference_input", ["planes", "scaled"])
def test_film_starts_as_the_network_without_it_and_keeps_its_layer_names(preference_input):
    env, plain, obs = _network(preference_input)
    _, film, _ = _network(preference_input, film=True)
    key = jax.random.PRNGKey(0)
    base = init_params(plain, key, env.observation_shape)
    modulated = init_params(film, key, env.observation_shape)
    film_layers = {name for name in modulated["params"] if name.startswith("film_")}
    assert film_layers == {"film_conv_0", "film_conv_1", "film_trunk"}
    # the other layers: the same names, shapes and initial values as without FiLM
    shared = {k: v for k, v in modulated["params"].items() if k not in film_layers}
    assert jax.tree.map(np.shape, shared) == jax.tree.map(np.shape, base["params"])
    for name in layer_names(film).values():
        np.testing.assert_array_equal(shared[name]["kernel"], base["params"][name]["kernel"])
    w = jnp.array([[0.3, 0.7]])
    # zero-initialised FiLM is the identity
    np.testing.assert_allclose(
        film.apply(modulated, obs[None], w)[0], plain.apply(base, obs[None], w)[0], atol=1e-6
    )
    # and once trained it is not: a FiLM layer's output changes the logits
    moved = jax.tree.map(lambda x: x, modulated)
    moved["params"]["film_trunk"]["kernel"] = jnp.ones_like(
        modulated["params"]["film_trunk"]["kernel"]
    )
    assert (
        np.abs(film.apply(moved, obs[None], w)[0] - film.apply(modulated, obs[None], w)[0]).max()
        > 1e-4
    )


def test_film_of_runs_before_it_was_a_field_reads_as_planes_with_film():
    config = PPOConfig.from_dict({**PPOConfig().to_dict(), "preference_input": "film"})
    assert (config.preference_input, config.film) == ("planes", True)
    config = PPOConfig.from_dict({**PPOConfig(preference_input="scaled").to_dict()})
    assert (config.preference_input, config.film) == ("scaled", False)
    with pytest.raises(
        ValueError, match="preference_input must be one of planes, weighted, scaled"
    ):
        PPOConfig(preference_input="film").validate()


def test_film_needs_a_grid_network():
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="film modulates the grid network"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", film=True), dst)


def test_film_gradient_reaches_the_modulation():
    env, film, obs = _network("scaled", film=True)
    params = init_params(film, jax.random.PRNGKey(0), env.observation_shape)

    def loss(p):
        logits, values = film.apply(p, obs[None], jnp.array([[0.6, 0.4]]))
        return logits.sum() + values.sum()

    grads = jax.grad(loss)(params)["params"]
    assert float(jnp.abs(grads["film_trunk"]["kernel"]).sum()) > 0


def test_thesis_default_is_planes_and_bad_values_are_refused():
    assert PPOConfig().preference_input == "planes"
    with pytest.raises(
        ValueError, match="preference_input must be one of planes, weighted, scaled"
    ):
        PPOConfig(preference_input="gated").validate()


@pytest.mark.parametrize("env_id", ["gather-2obj", "gather-3obj"])
def test_egocentric_view_puts_the_agent_at_the_centre_and_each_cell_at_its_offset(env_id):
    env, params = make(env_id)
    for seed in range(4):
        obs, state = env.reset(jax.random.PRNGKey(seed), params)
        obs = np.asarray(obs)
        height, width, channels = obs.shape
        view = np.asarray(egocentric_view(jnp.asarray(obs)[None], env.agent_channel))[0]
        assert view.shape == (2 * height - 1, 2 * width - 1, channels)
        row, col = np.asarray(state.agent_pos)
        expected = np.zeros_like(view)  # beyond the border: 0 in every plane
        for h in range(height):
            for w in range(width):
                expected[h - row + height - 1, w - col + width - 1] = obs[h, w]
        np.testing.assert_array_equal(view, expected)
        assert view[height - 1, width - 1, env.agent_channel] == 1.0


def test_egocentric_network_convolves_the_larger_view_and_needs_an_agent_plane():
    env, _ = make("gather-2obj")
    config = PPOConfig(egocentric=True, **SMALL)
    network = make_network(config, env)
    params = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    trunk = params["params"][layer_names(network)["trunk"]]["kernel"]
    assert trunk.shape[0] == 15 * 15 * SMALL["conv_features"][-1]  # (2H - 1)(2W - 1) F
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="egocentric needs a grid observation"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", egocentric=True), dst)


def test_space_to_depth_moves_every_cell_into_the_channels_of_its_block():
    x = np.random.default_rng(0).normal(size=(2, 15, 13, 3)).astype(np.float32)
    folded = np.asarray(space_to_depth(jnp.asarray(x), 2))
    assert folded.shape == (2, 8, 7, 12)
    padded = np.zeros((2, 16, 14, 3), np.float32)  # zero cells at the bottom and the right
    padded[:, :15, :13] = x
    for i, j, dy, dx in np.ndindex(8, 7, 2, 2):
        channels = slice((dy * 2 + dx) * 3, (dy * 2 + dx + 1) * 3)
        np.testing.assert_array_equal(folded[:, i, j, channels], padded[:, 2 * i + dy, 2 * j + dx])
    np.testing.assert_array_equal(space_to_depth(jnp.asarray(x), 1), x)
    with pytest.raises(ValueError, match="block must be >= 1"):
        space_to_depth(jnp.asarray(x), 0)
    with pytest.raises(ValueError, match="space_to_depth must be a positive integer"):
        PPOConfig(space_to_depth=0).validate()
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="space_to_depth=2 needs a grid observation"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", space_to_depth=2), dst)


def test_folded_network_convolves_a_quarter_of_the_view_with_every_cell_as_input():
    env, params = make("gather-2obj")
    config = PPOConfig(egocentric=True, space_to_depth=2, preference_input="weighted", **SMALL)
    network = make_network(config, env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    layers = variables["params"]
    channels = env.observation_shape[-1]
    # the grid's planes and the value plane folded 2 x 2, the K constant planes once
    assert layers["Conv3x3_0"]["kernel"].shape[2] == 4 * (channels + 1) + env.num_objectives
    trunk = layers[layer_names(network)["trunk"]]["kernel"]
    assert trunk.shape[0] == 8 * 8 * SMALL["conv_features"][-1]  # ceil(15 / 2)^2 F
    w = jnp.array([[0.5, 0.5]])
    # nothing is lost: an item moved to the other cell of its 2 x 2 block changes the output
    # (pooling the block would not); on the grid as it is, so the blocks are the grid's
    network = make_network(dataclasses.replace(config, egocentric=False), env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    obs, _ = env.reset(jax.random.PRNGKey(3), params)
    first, stop = env.item_channels
    empty = obs.at[..., first:stop].set(0.0)
    open_cells = np.asarray(empty[..., env.free_channel] - empty[..., env.agent_channel]) == 1
    row, col = next((r, c) for r, c in np.argwhere(open_cells[:, ::2] & open_cells[:, 1::2]))
    outputs = [
        network.apply(variables, empty.at[row, 2 * col + dx, first].set(1.0)[None], w)[1]
        for dx in (0, 1)
    ]
    assert not np.allclose(outputs[0], outputs[1])


@pytest.mark.parametrize("env_id", ["gather-2obj", "gather-3obj"])
def test_no_op_actions_are_exactly_those_the_environment_leaves_in_place(env_id):
    """Over random layouts with walls and states after random actions, an action is masked
    iff ``GatheringEnv.step`` leaves the agent where it is and collects nothing."""
    env, params = make(env_id)
    walls = jax.random.uniform(jax.random.PRNGKey(1), params.walls.shape) < 0.2
    params = dataclasses.replace(params, walls=walls)
    for seed in range(40):
        key = jax.random.PRNGKey(seed)
        obs, state = env.reset(key, params)
        for action in jax.random.randint(key, (seed % 7,), 0, 8):  # a few steps in
            obs, state, *_ = env.step(key, state, action, params)
        masked = np.asarray(
            no_op_actions(obs, env.free_channel, env.agent_channel, env.item_channels)
        )
        for action in range(8):
            _, after, reward, *_ = env.step(key, state, action, params)
            stays = bool((after.agent_pos == state.agent_pos).all()) and not reward.any()
            assert masked[action] == stays, (seed, action)


def test_masked_network_never_samples_a_no_op_and_needs_a_gathering_grid():
    env, params = make("gather-2obj")
    network = make_network(PPOConfig(mask_no_ops=True, **SMALL), env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    keys = jax.random.split(jax.random.PRNGKey(2), 64)
    obs = jax.vmap(lambda k: env.reset(k, params)[0])(keys)
    logits, _ = network.apply(variables, obs, jnp.full((64, 2), 0.5))
    masked = no_op_actions(obs, env.free_channel, env.agent_channel, env.item_channels)
    probs = jax.nn.softmax(logits)
    assert float(jnp.where(masked, probs, 0.0).max()) == 0.0
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-6)
    assert bool((~masked).any(-1).all())  # open grids: some action always moves the agent
    walled_in = mask_logits(jnp.zeros((1, 8)), jnp.ones((1, 8), bool))
    np.testing.assert_array_equal(walled_in, jnp.zeros((1, 8)))  # nothing to mask to
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="mask_no_ops needs"):
        make_network(PPOConfig(env_id="deep-sea-treasure-v0", mask_no_ops=True), dst)


def _direction_probabilities(network, variables, obs, w, env):
    """``(4,)`` the probability of going each way: a direction's move and collect summed."""
    probs = jax.nn.softmax(network.apply(variables, obs[None], w[None])[0][0])
    groups = np.asarray(direction_groups(env.action_directions))
    return np.array([float(probs[groups == d].sum()) for d in range(4)])


@pytest.mark.parametrize("direction_logits", [True, False])
def test_shared_direction_logits_leave_the_policy_blind_to_items_worth_nothing(direction_logits):
    """At w = [1, 0, 0] with the item planes scaled, an item of objective 2 next to the agent
    changes nothing the network sees but the no-op mask (its cell's move is masked, its collect
    not). With one logit per direction the way the policy goes is then exactly the same; with
    a logit per action it is not: the mask showed it the item."""
    env, params = make("gather-3obj")
    config = PPOConfig(
        env_id="gather-3obj",
        preference_input="scaled",
        mask_no_ops=True,
        direction_logits=direction_logits,
        **SMALL,
    )
    network = make_network(config, env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    first, _ = env.item_channels
    w = jnp.array([1.0, 0.0, 0.0])
    changed = []
    for seed in range(8):
        obs, state = env.reset(jax.random.PRNGKey(seed), params)
        row, col = (int(v) for v in state.agent_pos)
        before = _direction_probabilities(network, variables, obs, w, env)
        for drow, dcol in env.action_directions[:4]:
            r, c = row + drow, col + dcol
            if not (0 <= r < obs.shape[0] and 0 <= c < obs.shape[1]):
                continue
            if obs[r, c, first:].sum() > 0 or obs[r, c, env.free_channel] == 0:
                continue
            hidden = obs.at[r, c, first + 1].set(1.0)  # worth w_2 = 0
            after = _direction_probabilities(network, variables, hidden, w, env)
            changed.append(np.abs(after - before).max())
    assert len(changed) > 10
    if direction_logits:  # the same logits; the softmax's sums differ only by rounding
        assert max(changed) < 1e-6
    else:
        assert min(changed) > 1e-4


def test_direction_logits_share_one_head_output_per_direction_and_need_the_mask():
    env, params = make("gather-2obj")
    np.testing.assert_array_equal(direction_groups(env.action_directions), [0, 1, 2, 3, 0, 1, 2, 3])
    np.testing.assert_array_equal(direction_groups(((0, 1), (0, 0), (0, 0), (0, 1))), [0, 1, 2, 0])
    config = PPOConfig(mask_no_ops=True, direction_logits=True, **SMALL)
    network = make_network(config, env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    outputs = {leaf.shape for leaf in jax.tree.leaves(variables["params"])}
    assert (config.head_features, 4) in outputs and (config.head_features, 8) not in outputs
    obs, _ = env.reset(jax.random.PRNGKey(1), params)
    logits, _ = network.apply(variables, obs[None], jnp.array([[0.5, 0.5]]))
    masked = np.asarray(no_op_actions(obs, env.free_channel, env.agent_channel, env.item_channels))
    assert logits.shape == (1, 8) and bool((~masked[:4] | ~masked[4:]).all())
    kept = np.where(masked, np.nan, np.asarray(logits[0]))
    ways = np.where(np.isnan(kept[:4]), kept[4:], kept[:4])
    assert np.isfinite(ways).all()  # open grid, one kept action per direction
    with pytest.raises(ValueError, match="direction_logits .* needs mask_no_ops"):
        make_network(PPOConfig(direction_logits=True, **SMALL), env)
    dst, _ = make("deep-sea-treasure-v0")
    with pytest.raises(ValueError, match="needs"):
        make_network(
            PPOConfig(env_id="deep-sea-treasure-v0", mask_no_ops=True, direction_logits=True),
            dst,
        )


@pytest.mark.parametrize(
    "field",
    [
        ("preference_input", "weighted"),
        ("preference_input", "scaled"),
        ("film", True),
        ("egocentric", True),
        ("mask_no_ops", True),
        ("space_to_depth", 2),
        ("attention_layers", 1),
        ("symmetry", "flips"),
        ("direction_logits", True, {"mask_no_ops": True}),
    ],
)
def test_each_input_trains_and_reloads(field, tmp_path):
    from conftest import TINY

    from gpbppo.policy import load_policy
    from gpbppo.training import train

    name, value, *needs = field
    config = PPOConfig(**{**TINY, **(needs[0] if needs else {}), name: value, "total_steps": 512})
    policy = train(config, seed=0, out=tmp_path / "run", progress=False)
    loaded = load_policy(tmp_path / "run")
    assert getattr(loaded.network, name) == value
    obs, _ = policy.env.reset(jax.random.PRNGKey(0), policy.env_params)
    w = jnp.array([[1.0, 0.0]])
    np.testing.assert_array_equal(
        loaded.network.apply(loaded.params, obs[None], w)[0],
        policy.network.apply(policy.params, obs[None], w)[0],
    )
