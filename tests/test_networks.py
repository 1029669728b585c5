"""The actor-critic: conv3x3 and its hand-written gradient equal lax.conv's; shapes and conditioning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo.networks import ActorCritic, Conv3x3, conv3x3, init_params, layer_names


def _reference_conv(x, kernel):
    return jax.lax.conv_general_dilated(
        x, kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )


def test_conv3x3_equals_lax_conv():
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 6, 5, 4))
    module = Conv3x3(7)
    params = module.init(jax.random.PRNGKey(1), x)
    kernel, bias = params["params"]["kernel"], params["params"]["bias"]
    assert kernel.shape == (3, 3, 4, 7) and bias.shape == (7,)
    ours = module.apply(params, x)
    np.testing.assert_allclose(
        np.asarray(ours), np.asarray(_reference_conv(x, kernel) + bias), atol=1e-5
    )


@pytest.mark.parametrize("shape", [(3, 8, 8, 6), (2, 10, 7, 32), (1, 4, 4, 1)])
def test_conv3x3_gradients_equal_autodiff_of_lax_conv(shape):
    """The custom VJP (input and kernel gradients), also under jit inside lax.scan."""
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    kernel = jax.random.normal(jax.random.PRNGKey(1), (3, 3, shape[-1], 5))
    weights = jax.random.normal(jax.random.PRNGKey(2), (*shape[:-1], 5))

    def loss(conv):
        return lambda x, k: jnp.sum(jnp.tanh(conv(x, k)) * weights)

    expected = jax.grad(loss(_reference_conv), argnums=(0, 1))(x, kernel)
    ours = jax.grad(loss(conv3x3), argnums=(0, 1))(x, kernel)

    @jax.jit
    def in_scan(x, k):
        def body(carry, _):
            grads = jax.grad(loss(conv3x3), argnums=(0, 1))(x, k)
            return carry, grads

        return jax.lax.scan(body, 0.0, None, 2)[1]

    scanned = jax.tree.map(lambda g: g[1], in_scan(x, kernel))
    for got in (ours, scanned):
        for a, b in zip(got, expected, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-4)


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


@pytest.mark.parametrize("batched", [(True, True), (True, False), (False, True)])
def test_conv3x3_under_vmap_equals_one_call_per_item(batched):
    """vmapped training runs (batched kernels) and vmapped episodes (one kernel) both batch."""
    runs = 3
    xs = jax.random.normal(jax.random.PRNGKey(0), (runs, 2, 5, 4, 3))
    kernels = jax.random.normal(jax.random.PRNGKey(1), (runs, 3, 3, 3, 6))
    x_axis, k_axis = (0 if batched[0] else None), (0 if batched[1] else None)
    x_in, k_in = (xs if batched[0] else xs[0]), (kernels if batched[1] else kernels[0])

    def loss(x, k):
        return jnp.sum(jnp.sin(conv3x3(x, k)))

    value_and_grads = jax.vmap(jax.value_and_grad(loss, argnums=(0, 1)), (x_axis, k_axis))
    values, (grad_x, grad_k) = jax.jit(value_and_grads)(x_in, k_in)
    for i in range(runs):
        x_i, k_i = (xs[i] if batched[0] else xs[0]), (kernels[i] if batched[1] else kernels[0])
        expected_value, (ex, ek) = jax.value_and_grad(
            lambda x, k: jnp.sum(jnp.sin(_reference_conv(x, k))), argnums=(0, 1)
        )(x_i, k_i)
        np.testing.assert_allclose(values[i], expected_value, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(grad_x[i], ex, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(grad_k[i], ek, rtol=1e-4, atol=1e-4)


def test_layer_names_name_each_dense_layer_by_its_role():
    network = ActorCritic(
        num_actions=8, num_objectives=3, conv_features=(4,), trunk_features=16, head_features=12
    )
    params = init_params(network, jax.random.PRNGKey(0), (5, 5, 5))["params"]
    names = layer_names(network)
    assert set(names.values()) == {n for n in params if n.startswith("Dense")}
    shape = {role: params[name]["kernel"].shape for role, name in names.items()}
    assert shape["trunk"] == (5 * 5 * 4, 16)
    assert shape["actor_hidden"] == shape["critic_hidden"] == (16 + 3, 12)  # w concatenated
    assert shape["actor_output"] == (12, 8)  # one logit per action
    assert shape["critic_output"] == (12, 3)  # one value per objective
