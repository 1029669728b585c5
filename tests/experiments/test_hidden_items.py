"""``scripts/hidden_items.py``: whether the no-op mask shows a policy the items its input hides
(at [1, 0, 0] on gather-3obj, with the item planes scaled by the preference)."""

import jax
import jax.numpy as jnp
import numpy as np
from conftest import load_script

from gpbppo.envs.registry import make
from gpbppo.networks import init_params, make_network
from gpbppo.ppo import PPOConfig

W = np.array([1.0, 0.0, 0.0], np.float32)


hidden_items = load_script("hidden_items")


def _network(direction_logits: bool, bias):
    """A small masked, scaled network whose actor output is ``bias`` (its kernel near 0)."""
    env, params = make("gather-3obj")
    config = PPOConfig(
        env_id="gather-3obj",
        preference_input="scaled",
        mask_no_ops=True,
        direction_logits=direction_logits,
        conv_features=(8, 8),
        trunk_features=16,
        head_features=16,
    )
    network = make_network(config, env)
    variables = init_params(network, jax.random.PRNGKey(0), env.observation_shape)
    layers = variables["params"]
    head = next(
        k for k in layers if k.startswith("Dense") and layers[k]["bias"].shape == (len(bias),)
    )
    layers[head]["bias"] = jnp.asarray(bias, jnp.float32)
    return env, params, network, variables


def _steps(env, params, network, variables, direction: int, hidden: bool):
    """Records (observations, actions) of the steps where the greedy policy goes ``direction``
    (0-3) on fresh layouts with no item next to the agent, the cell that way holding an item of
    objective 2 (``hidden``, worth 0 at ``W``) or empty."""
    first, _ = env.item_channels
    obs_list, actions = [], []
    for seed in range(120):
        obs, state = env.reset(jax.random.PRNGKey(seed), params)
        row, col = (int(v) for v in state.agent_pos)
        cells = [(row + dr, col + dc) for dr, dc in env.action_directions[:4]]
        inside = [0 <= r < obs.shape[0] and 0 <= c < obs.shape[1] for r, c in cells]
        if not all(inside) or any(obs[r, c, first:].sum() > 0 for r, c in cells):
            continue
        if hidden:
            obs = obs.at[cells[direction][0], cells[direction][1], first + 1].set(1.0)
        logits, _ = network.apply(variables, obs[None], jnp.asarray(W)[None])
        action = int(jnp.argmax(logits[0]))
        if action % 4 == direction:
            obs_list.append(np.asarray(obs))
            actions.append(action)
    assert len(actions) >= 10
    return np.stack(obs_list), np.asarray(actions)


def test_a_policy_whose_collects_outrank_its_moves_is_drawn_to_every_hidden_item():
    # collects far above moves, and of the moves up: without the item it goes up
    env, params, network, variables = _network(False, [5.0, 0, 0, 0, 10, 10, 10, 10])
    obs, actions = _steps(env, params, network, variables, direction=1, hidden=True)
    assert (actions == 5).all()  # the collect into the hidden item below
    steps = np.arange(len(actions))
    assert hidden_items.turned_away(network, variables, env, obs, actions, steps, W, 1) == 1.0


def test_a_policy_whose_moves_outrank_its_collects_is_turned_away_by_every_hidden_item():
    # up first, then down: an item above masks the move up, and its collect is worth less
    env, params, network, variables = _network(False, [10.0, 5, 0, 0, 0, 0, 0, 0])
    obs, actions = _steps(env, params, network, variables, direction=0, hidden=False)
    steps = np.arange(len(actions))
    assert hidden_items.turned_away(network, variables, env, obs, actions, steps, W, 1) == 1.0


def test_a_policy_with_one_logit_per_direction_is_neither_drawn_nor_turned_away():
    env, params, network, variables = _network(True, [0.0, 5.0, 2.0, 1.0])  # down first
    for hidden in (True, False):
        obs, actions = _steps(env, params, network, variables, direction=1, hidden=hidden)
        steps = np.arange(len(actions))
        assert hidden_items.turned_away(network, variables, env, obs, actions, steps, W, 1) == 0.0
    assert np.isnan(hidden_items.turned_away(network, variables, env, obs, actions, [], W, 1))
