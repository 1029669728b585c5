"""``scripts/hidden_items.py``: the share of the items worth nothing that the no-op mask drew a
policy to, on episodes a network plays greedily at [1, 0, 0] on gather-3obj."""

import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.envs.registry import make
from gpbppo.networks import init_params, make_network
from gpbppo.ppo import PPOConfig

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("hidden_items", ROOT / "scripts/hidden_items.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


hidden_items = _script()


def _network(direction_logits):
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
    return env, params, network, variables


def _actor_output(variables, num_logits: int) -> str:
    """The name of the actor head's last layer: the dense layer with ``num_logits`` outputs."""
    layers = variables["params"]
    return next(
        k for k in layers if k.startswith("Dense") and layers[k]["bias"].shape == (num_logits,)
    )


def _hidden_collects(env, params, network, variables, w):
    """Observations with one item of objective 2 (worth 0 at ``w``) put next to the agent,
    below, left or right of it, on layouts where no other item is next to it and the cell
    above is empty: the steps where the greedy policy collects that item, as the episodes'
    records (observation, action, reward)."""
    first, _ = env.item_channels
    directions = env.action_directions
    obs_list, actions = [], []
    for seed in range(120):
        obs, state = env.reset(jax.random.PRNGKey(seed), params)
        row, col = (int(v) for v in state.agent_pos)
        cells = [(row + dr, col + dc) for dr, dc in directions[:4]]
        inside = [0 <= r < obs.shape[0] and 0 <= c < obs.shape[1] for r, c in cells]
        if not all(inside) or any(obs[r, c, first:].sum() > 0 for r, c in cells):
            continue
        d = 1 + seed % 3  # down, left or right
        hidden = obs.at[cells[d][0], cells[d][1], first + 1].set(1.0)
        logits, _ = network.apply(variables, hidden[None], w[None])
        action = int(jnp.argmax(logits[0]))
        if action == 4 + d:
            obs_list.append(np.asarray(hidden))
            actions.append(action)
    rewards = np.tile([0.0, 1.0, 0.0], (len(actions), 1))
    return np.stack(obs_list), np.asarray(actions), rewards


def test_a_policy_whose_collects_outrank_its_moves_is_drawn_to_every_hidden_item():
    env, params, network, variables = _network(direction_logits=False)
    head = _actor_output(variables, 8)
    # collects far above moves, and of the moves up: an item next to it always draws it in
    variables["params"][head]["bias"] = jnp.array([5.0, 0, 0, 0, 10, 10, 10, 10])
    w = jnp.array([1.0, 0.0, 0.0])
    obs, actions, rewards = _hidden_collects(env, params, network, variables, w)
    count, drawn = hidden_items.drawn_by_mask(network, variables, env, obs, actions, rewards, w)
    assert count >= 10 and drawn == 1.0  # without the item it goes up


def test_a_policy_with_one_logit_per_direction_is_never_drawn():
    env, params, network, variables = _network(direction_logits=True)
    head = _actor_output(variables, 4)
    variables["params"][head]["bias"] = jnp.array([0.0, 5.0, 5.0, 5.0])  # not up
    w = jnp.array([1.0, 0.0, 0.0])
    obs, actions, rewards = _hidden_collects(env, params, network, variables, w)
    count, drawn = hidden_items.drawn_by_mask(network, variables, env, obs, actions, rewards, w)
    assert count >= 10 and drawn == 0.0  # it went that way whether the item was there or not
    assert (
        hidden_items.drawn_by_mask(network, variables, env, obs[:0], actions[:0], rewards[:0], w)[0]
        == 0
    )  # no such step: nothing to count
