"""The actor-critic: the shifted-slice convolution equals lax.conv; shapes and conditioning."""

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.networks import ActorCritic, Conv3x3, init_params


def test_conv3x3_equals_lax_conv():
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 6, 5, 4))
    module = Conv3x3(7)
    params = module.init(jax.random.PRNGKey(1), x)
    ours = module.apply(params, x)
    kernel = params["params"]["Dense_0"]["kernel"].reshape(3, 3, 4, 7)
    bias = params["params"]["Dense_0"]["bias"]
    reference = (
        jax.lax.conv_general_dilated(
            x, kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
        )
        + bias
    )
    np.testing.assert_allclose(np.asarray(ours), np.asarray(reference), atol=1e-5)


def test_actor_critic_shapes_and_preference_conditioning():
    net = ActorCritic(num_actions=8, num_objectives=3)
    params = init_params(net, jax.random.PRNGKey(0), (10, 10, 5))
    obs = jax.random.bernoulli(jax.random.PRNGKey(1), 0.2, (4, 7, 10, 10, 5)).astype(jnp.float32)
    w = jnp.broadcast_to(jnp.array([0.2, 0.3, 0.5]), (4, 7, 3))
    logits, values = net.apply(params, obs, w)
    assert logits.shape == (4, 7, 8) and values.shape == (4, 7, 3)
    # a different preference changes the critic's output for the same observation
    _, values_other = net.apply(params, obs, jnp.broadcast_to(jnp.array([1.0, 0, 0]), (4, 7, 3)))
    assert not np.allclose(np.asarray(values), np.asarray(values_other))
