"""The registry answers by capability: an ``EnvKind`` says how an environment is stepped and
whether it is a gathering grid; unknown ids raise ``UnknownEnvironment``, not a message to
match."""

import jax
import pytest
from conftest import SMALL_NET

from gpbppo.envs.kinds import EnvKind, UnknownEnvironment
from gpbppo.envs.registry import env_kind, is_gathering, load_env, make, make_env
from gpbppo.networks import init_params, make_network
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig


@pytest.mark.parametrize(
    "env_id, rollout, expected",
    [
        ("gather-2obj", "auto", EnvKind("gather-2obj", "jax", True)),
        ("gather-3obj-v0", "jax", EnvKind("gather-3obj-v0", "jax", True)),
        ("deep-sea-treasure-v0", "auto", EnvKind("deep-sea-treasure-v0", "jax", False)),
        ("deep-sea-treasure-v0", "host", EnvKind("deep-sea-treasure-v0", "host", False)),
        ("four-room-v0", "auto", EnvKind("four-room-v0", "host", False)),
    ],
)
def test_the_kind_of_an_id_is_known_without_building_it(env_id, rollout, expected):
    kind = env_kind(env_id, rollout)
    assert kind == expected
    assert kind.is_jax == (expected.rollout == "jax") and kind.is_host == (not kind.is_jax)
    assert is_gathering(env_id) == expected.gathering


@pytest.mark.parametrize(
    "env_id, rollout, message",
    [
        ("gather-2obj", "host", "runs in JAX only"),
        ("four-room-v0", "jax", "no JAX version"),
        ("gather-2obj", "gpu", "rollout must be one of"),
    ],
)
def test_impossible_rollouts_are_refused(env_id, rollout, message):
    with pytest.raises(ValueError, match=message):
        env_kind(env_id, rollout)


def test_loaded_jax_envs_carry_their_kind_and_params():
    loaded = load_env("gather-2obj-v0")
    assert loaded.kind.is_jax and loaded.kind.gathering and loaded.num_objectives == 2
    assert loaded.params is not None
    env, params = make_env("gather-2obj-v0")  # the same, as a pair
    assert env == loaded.env and jax.tree.structure(params) == jax.tree.structure(loaded.params)


def test_unknown_ids_raise_their_own_error():
    with pytest.raises(UnknownEnvironment, match="unknown environment id 'gather-2ob'.*mean"):
        make("gather-2ob")
    # on the host path too (without MO-Gymnasium: the error names the missing extra)
    pytest.importorskip("mo_gymnasium")
    with pytest.raises(UnknownEnvironment, match="unknown .*'no-such-env'.*JAX environments"):
        load_env("no-such-env")


def test_policies_answer_what_they_can_do_by_their_kind():
    config = PPOConfig(env_id="deep-sea-treasure-v0", mlp_features=(8,), head_features=8)
    loaded = load_env(config.env_id)
    params = init_params(make_network(config, loaded.env), jax.random.PRNGKey(0), (2,))
    policy = policy_from_params(config, params, env=loaded.env, env_params=loaded.params)
    assert policy.env is loaded.env  # the environment given is used, not built again
    assert policy.env_kind == EnvKind("deep-sea-treasure-v0", "jax", False)
    with pytest.raises(ValueError, match="play needs a policy trained on a gathering"):
        policy.require_gathering("play")
    grid = PPOConfig(**SMALL_NET)
    loaded = load_env(grid.env_id)
    params = init_params(make_network(grid, loaded.env), jax.random.PRNGKey(0), (8, 8, 4))
    assert policy_from_params(grid, params).require_gathering("play").env_kind.gathering
