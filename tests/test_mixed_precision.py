"""Mixed precision (issue 17): the bf16-operand / fp32-accumulate dense and conv ops match the
float32 ones within bf16's tolerance (forward, gradients, under jit in lax.scan and under vmap),
the float32 network is bit-identical to the network as it was before ``precision`` existed,
the config field is validated, a bf16 run trains, and checkpoints load across precisions."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY

from gpbppo import mixed_precision
from gpbppo.checkpoint import read_checkpoint, save_checkpoint, unflatten_named
from gpbppo.networks import (
    ActorCritic,
    Conv3x3,
    MLPActorCritic,
    augment,
    init_params,
    make_network,
)
from gpbppo.policy import load_policy
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.ppo.config import PRECISIONS
from gpbppo.run_dir import run_meta

# bf16 keeps 8 bits of mantissa: each operand is rounded by up to 2^-9 relative, and a
# product of two rounded operands, summed in fp32, lands within ~1% of the fp32 result
RTOL = 2e-2


def _close(got, expected, rtol=RTOL):
    """Within ``rtol`` of the largest magnitude of ``expected`` (elementwise relative error
    is meaningless where sums cancel to near 0)."""
    got, expected = np.asarray(got), np.asarray(expected)
    assert got.dtype == np.float32 and got.shape == expected.shape
    scale = np.abs(expected).max()
    np.testing.assert_allclose(got, expected, rtol=0, atol=rtol * scale)


def _reference_conv(x, kernel):
    return jax.lax.conv_general_dilated(
        x, kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )


# --- the ops ----------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(6, 40), (2, 3, 40)])
def test_dense_matches_float32_forward_and_gradients(shape):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    kernel = jax.random.normal(jax.random.PRNGKey(1), (40, 7)) / 40**0.5
    weights = jax.random.normal(jax.random.PRNGKey(2), (*shape[:-1], 7))

    def loss(matmul):
        return lambda x, k: jnp.sum(jnp.tanh(matmul(x, k)) * weights)

    _close(mixed_precision.dense(x, kernel), x @ kernel)
    expected = jax.grad(loss(jnp.matmul), argnums=(0, 1))(x, kernel)
    got = jax.jit(jax.grad(loss(mixed_precision.dense), argnums=(0, 1)))(x, kernel)
    for a, b in zip(got, expected, strict=True):
        _close(a, b)


def test_dense_and_conv_multiply_bf16_operands_into_float32_in_both_directions():
    """The lowered forward and backward products take bf16 operands and give fp32 results
    (the fast path); bf16 in and bf16 out would not be."""
    cases = (
        (mixed_precision.dense, jnp.ones((4, 8)), jnp.ones((8, 3)), "dot_general", 3),
        # forward and input gradient are convolutions, the kernel gradient one matmul
        (mixed_precision.conv3x3, jnp.ones((2, 5, 5, 3)), jnp.ones((3, 3, 3, 4)), "convolution", 2),
    )
    for op, x, kernel, product, count in cases:
        grad = jax.value_and_grad(lambda x, k, op=op: jnp.sum(op(x, k) ** 2), argnums=(0, 1))
        text = jax.jit(grad).lower(x, kernel).as_text()
        lines = [line for line in text.splitlines() if f"stablehlo.{product}" in line]
        lines += [line for line in text.splitlines() if "stablehlo.dot_general" in line] * (
            product != "dot_general"
        )
        assert len(lines) == count + (product != "dot_general")
        for line in lines:
            operands, result = line.rsplit("->", 1)
            assert "xf32>" not in operands and operands.count("xbf16>") == 2, line
            assert "xf32>" in result, line


def test_dense_refuses_contractions_flax_dense_does_not_ask_for():
    x = jnp.ones((2, 3, 4))
    with pytest.raises(ValueError, match="supports only"):
        mixed_precision.dot_general(x, jnp.ones((3, 5)), (((1,), (0,)), ((), ())))


@pytest.mark.parametrize("shape", [(3, 8, 8, 6), (2, 10, 7, 32), (1, 4, 4, 1)])
def test_conv3x3_matches_float32_forward_and_gradients_also_inside_scan(shape):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    # scaled as the orthogonal initialiser scales it: outputs O(1), where tanh bends
    kernel = jax.random.normal(jax.random.PRNGKey(1), (3, 3, shape[-1], 5)) / (3 * shape[-1] ** 0.5)
    weights = jax.random.normal(jax.random.PRNGKey(2), (*shape[:-1], 5))

    def loss(conv):
        return lambda x, k: jnp.sum(jnp.tanh(conv(x, k)) * weights)

    _close(mixed_precision.conv3x3(x, kernel), _reference_conv(x, kernel))
    expected = jax.grad(loss(_reference_conv), argnums=(0, 1))(x, kernel)
    ours = jax.grad(loss(mixed_precision.conv3x3), argnums=(0, 1))(x, kernel)

    @jax.jit
    def in_scan(x, k):
        def body(carry, _):
            return carry, jax.grad(loss(mixed_precision.conv3x3), argnums=(0, 1))(x, k)

        return jax.lax.scan(body, 0.0, None, 2)[1]

    scanned = jax.tree.map(lambda g: g[1], in_scan(x, kernel))
    for got in (ours, scanned):
        for a, b in zip(got, expected, strict=True):
            _close(a, b)


@pytest.mark.parametrize("batched", [(True, True), (True, False), (False, True)])
def test_conv3x3_and_dense_under_vmap_equal_one_call_per_item(batched):
    """vmapped training runs (batched kernels) and vmapped episodes (one kernel): the custom
    batching rules give each item's own result (the same bf16 op, so equal to float32
    rounding), value and gradients."""
    runs = 3
    xs = jax.random.normal(jax.random.PRNGKey(0), (runs, 2, 5, 4, 3))
    kernels = jax.random.normal(jax.random.PRNGKey(1), (runs, 3, 3, 3, 6))
    dense_kernels = jax.random.normal(jax.random.PRNGKey(2), (runs, 5 * 4 * 6, 4))
    x_axis, k_axis = (0 if batched[0] else None), (0 if batched[1] else None)
    x_in = xs if batched[0] else xs[0]
    k_in = (kernels, dense_kernels) if batched[1] else (kernels[0], dense_kernels[0])

    def loss(x, ks):
        h = jnp.sin(mixed_precision.conv3x3(x, ks[0])).reshape(x.shape[0], -1)
        return jnp.sum(jnp.sin(mixed_precision.dense(h, ks[1])))

    value_and_grads = jax.vmap(jax.value_and_grad(loss, argnums=(0, 1)), (x_axis, k_axis))
    values, (grad_x, grad_k) = jax.jit(value_and_grads)(x_in, k_in)
    for i in range(runs):
        x_i = xs[i] if batched[0] else xs[0]
        k_i = (kernels[i], dense_kernels[i]) if batched[1] else (kernels[0], dense_kernels[0])
        expected_value, (ex, ek) = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))(x_i, k_i)
        np.testing.assert_allclose(values[i], expected_value, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(grad_x[i], ex, rtol=1e-5, atol=1e-5)
        for got, want in zip(grad_k, ek, strict=True):
            np.testing.assert_allclose(got[i], want, rtol=1e-5, atol=1e-5)


# --- the networks -----------------------------------------------------------------------------


class _ActorCriticBeforePrecision(nn.Module):
    """``ActorCritic`` as it was written before the ``precision`` attribute (plain flax
    ``Dense`` layers, ``networks.conv3x3``): the float32 network must equal it bit for bit."""

    num_actions: int
    num_objectives: int

    @nn.compact
    def __call__(self, obs, preference):
        x = augment(obs, preference)
        for features in (32, 32):
            x = nn.relu(Conv3x3(features)(x))
        x = x.reshape(x.shape[0], -1)
        ortho = nn.initializers.orthogonal
        x = nn.relu(nn.Dense(128, kernel_init=ortho(np.sqrt(2)))(x))
        x = jnp.concatenate([x, preference], axis=-1)
        a = nn.relu(nn.Dense(128, kernel_init=ortho(np.sqrt(2)))(x))
        logits = nn.Dense(self.num_actions, kernel_init=ortho(0.01))(a)
        v = nn.relu(nn.Dense(128, kernel_init=ortho(np.sqrt(2)))(x))
        values = nn.Dense(self.num_objectives, kernel_init=ortho(1.0))(v)
        return logits, values


def _batch(key, n=12, shape=(8, 8, 4), k=2):
    obs = jax.random.bernoulli(key, 0.3, (n, *shape)).astype(jnp.float32)
    w = jax.random.dirichlet(jax.random.fold_in(key, 1), jnp.ones(k), (n,))
    return obs, w


def _equal(a, b) -> bool:
    return jax.tree.all(jax.tree.map(lambda x, y: np.array_equal(x, y), a, b))


def _outputs_and_gradients(network, params, obs, w):
    """``((logits, values), d/dparams of their sum of squares)``, one compiled call."""

    def loss(p):
        outputs = network.apply(p, obs, w)
        return sum(jnp.sum(y**2) for y in outputs), outputs

    (_, outputs), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(params)
    return outputs, grads


def test_the_float32_network_is_bit_identical_to_the_network_before_precision():
    """Same initial parameters for a seed (also: the compiled ``init_params`` gives what
    flax gives op by op), same outputs, same gradients."""
    before = _ActorCriticBeforePrecision(num_actions=8, num_objectives=2)
    now = make_network(PPOConfig(), PPO.create(PPOConfig()).env)
    assert now.precision == "float32" == PPOConfig().precision
    obs, w = _batch(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(5)
    params = before.init(key, obs[:1], w[:1])  # op by op, as init_params ran before
    assert _equal(params, init_params(now, key, (8, 8, 4)))
    assert _equal(
        _outputs_and_gradients(before, params, obs, w), _outputs_and_gradients(now, params, obs, w)
    )


@pytest.mark.parametrize("kind", ["cnn", "mlp"])
def test_bf16_networks_share_the_parameter_tree_and_match_float32_within_bf16(kind):
    if kind == "cnn":
        shape, k = (8, 8, 4), 2
        build = lambda p: ActorCritic(8, k, conv_features=(16, 16), precision=p)  # noqa: E731
    else:
        shape, k = (3,), 3
        bounds = dict(observation_low=(0.0,) * 3, observation_high=(1.0,) * 3)
        build = lambda p: MLPActorCritic(5, k, **bounds, precision=p)  # noqa: E731
    fp32, bf16 = build("float32"), build("bf16")
    key = jax.random.PRNGKey(2)
    params = init_params(fp32, key, shape)
    assert _equal(params, init_params(bf16, key, shape))  # same names, shapes and values
    obs, w = _batch(jax.random.PRNGKey(3), shape=shape, k=k)
    outputs, grads = _outputs_and_gradients(bf16, params, obs, w)
    expected_outputs, expected_grads = _outputs_and_gradients(fp32, params, obs, w)
    for got, expected in zip(outputs, expected_outputs, strict=True):
        _close(got, expected)
    for got, expected in zip(jax.tree.leaves(grads), jax.tree.leaves(expected_grads), strict=True):
        # summed over the batch through 3-4 layers of bf16 rounding: measured 0.2-6% in
        # norm; a wrong transpose or a dropped term would be ~100%
        error = np.linalg.norm(np.asarray(got) - expected) / np.linalg.norm(expected)
        assert got.dtype == jnp.float32 and error < 0.1


def test_unknown_precisions_are_refused():
    assert PRECISIONS == ("float32", "bf16")
    with pytest.raises(ValueError, match=r"config\.precision must be one of float32, bf16"):
        PPOConfig(precision="fp16").validate()
    with pytest.raises(ValueError, match="config.precision"):
        PPO.create(PPOConfig(precision="half"))
    with pytest.raises(ValueError, match="precision must be one of"):
        init_params(ActorCritic(8, 2, precision="fp8"), jax.random.PRNGKey(0), (4, 4, 4))
    # run.json files written before the field existed load as float32
    old = PPOConfig().to_dict()
    del old["precision"]
    assert PPOConfig.from_dict(old).precision == "float32"
    assert PPOConfig.from_dict({**old, "precision": "bf16"}).validate().precision == "bf16"


# two updates of one epoch; two convs, since the first stays float32
BF16_TINY = {**TINY, "total_steps": 128, "num_epochs": 1, "conv_features": (8, 8)}


def test_a_bf16_run_trains_with_finite_losses_and_float32_parameters():
    ppo = PPO.create(PPOConfig(**BF16_TINY, precision="bf16"))
    assert ppo.network.precision == "bf16"
    initial = ppo.init(jax.random.PRNGKey(1))
    runner, metrics = ppo.run(initial, ppo.config.num_updates)
    for name in ("losses/policy_loss", "losses/value_loss", "losses/entropy"):
        assert np.all(np.isfinite(np.asarray(metrics[name]))), name
    assert all(p.dtype == jnp.float32 for p in jax.tree.leaves(runner.params))
    # nothing of the state is kept in bf16 (optimiser moments, reward statistics, ...)
    assert not any(x.dtype == jnp.bfloat16 for x in jax.tree.leaves(runner))
    assert not _equal(initial.params, runner.params)  # it learned something


def test_a_checkpoint_loads_in_its_own_precision_and_in_the_other(tmp_path):
    config = PPOConfig(**BF16_TINY, precision="bf16")
    ppo = PPO.create(config)
    trained = init_params(ppo.network, jax.random.PRNGKey(1), ppo.env.observation_shape)
    trained = jax.tree.map(lambda x: x + 0.01, trained)  # not what a template would hold
    # the parameters as a run's checkpoint stores them ("state/params/...")
    meta = run_meta(config, seed=1, update=0)
    path = save_checkpoint(tmp_path / "step.npz", {"params": trained}, meta)
    loaded = load_policy(path)  # the run's own precision
    assert loaded.config.precision == "bf16" and loaded.network.precision == "bf16"
    assert _equal(loaded.params, trained)
    # the same file into a float32 network: one parameter tree, outputs within bf16
    as_fp32 = make_network(config.replace(precision="float32"), loaded.env)
    _, arrays = read_checkpoint(path)
    template = init_params(as_fp32, jax.random.PRNGKey(0), loaded.env.observation_shape)
    params = unflatten_named(template, arrays, "state/params")
    assert _equal(params, trained)
    obs, w = _batch(jax.random.PRNGKey(4))
    fp32_outputs = jax.jit(as_fp32.apply)(params, obs, w)
    for got, expected in zip(
        jax.jit(loaded.network.apply)(params, obs, w), fp32_outputs, strict=True
    ):
        _close(got, expected)
