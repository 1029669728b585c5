"""The GPB PPO actor-critic (docs/spec.md §3): CNN trunk over the preference-augmented grid, a dense
layer, the raw preference concatenated again, an actor head and a vector critic head; and its
MLP twin for vector observations (MO-Gymnasium environments), which shares the heads.

Shapes: ``obs (..., H, W, C)`` (or ``(..., D)`` for the MLP), ``preference (..., K)`` ->
``logits (..., A)``, ``values (..., K)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import TYPE_CHECKING

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from gpbppo import mixed_precision
from gpbppo.distributions import Categorical, Distribution, GaussianHead
from gpbppo.envs.gathering.env import DIRECTIONS
from gpbppo.mixed_precision import FLOAT32, check_precision

if TYPE_CHECKING:  # annotations only: the config's package imports this module
    from gpbppo.ppo.config import PPOConfig


def augment(obs: jax.Array, preference: jax.Array) -> jax.Array:
    """The thesis' state augmentation: append ``K`` constant planes holding ``w_i``.

    ``obs (..., H, W, C)``, ``preference (..., K)`` -> ``(..., H, W, C + K)``.
    """
    planes = jnp.broadcast_to(
        preference[..., None, None, :], (*obs.shape[:-1], preference.shape[-1])
    )
    return jnp.concatenate([obs, planes.astype(obs.dtype)], axis=-1)


_DIMENSIONS = ("NHWC", "HWIO", "NHWC")


@jax.custom_batching.custom_vmap
def _conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``lax.conv``, stride 1, "SAME" padding, NHWC x HWIO -> NHWC; batched by ``_vmap_conv``."""
    return jax.lax.conv_general_dilated(x, kernel, (1, 1), "SAME", dimension_numbers=_DIMENSIONS)


@_conv.def_vmap
def _vmap_conv(axis_size, in_batched, x, kernel):
    """vmap of a convolution: a batch of inputs with one kernel folds into the conv's own batch
    dimension; a batch of kernels (vmapped training runs) is mapped one kernel at a time.

    Why: vmap's default turns per-run kernels into one grouped convolution, which XLA:CPU runs
    on a slow path (ten vmapped runs trained at 0.3x the speed of the same runs in sequence).
    """
    x_batched, kernel_batched = in_batched
    if not kernel_batched:
        out = _conv(x.reshape(-1, *x.shape[2:]), kernel)
        return out.reshape(axis_size, -1, *out.shape[1:]), True
    if not x_batched:
        x = jnp.broadcast_to(x, (axis_size, *x.shape))
    return jax.lax.map(lambda pair: _conv(*pair), (x, kernel)), True


@jax.custom_vjp
def conv3x3(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """3x3, stride-1, zero-padded ("SAME") convolution: ``x (B, H, W, C)``, ``kernel (3, 3, C,
    F)`` (HWIO) -> ``(B, H, W, F)``, with a hand-written gradient.

    Why a custom VJP: inside ``lax.scan`` XLA:CPU runs autodiff's batch-grouped kernel-gradient
    convolution on a slow path (measured ~40x slower than the same op outside the loop, 95 ms
    vs 2.3 ms at B=128, 8x8x32). The input gradient stays a convolution; the kernel gradient
    is one matmul over channel-major patches (``_kernel_gradient``). Training steps/s vs
    the earlier shifted-slice ("im2col") network: ~1.4x on gather-2obj, ~1.9x on gather-3obj.
    """
    return _conv(x, kernel)


def _conv3x3_forward(x, kernel):
    return _conv(x, kernel), (x, kernel)


@jax.custom_batching.custom_vmap
def _kernel_gradient(x: jax.Array, grad: jax.Array) -> jax.Array:
    """``(3, 3, C, F)``: d/dkernel[dy, dx, c, f] = sum_{b,h,w} x_pad[b, h+dy, w+dx, c] grad[b, h, w, f].

    Patches laid out ``(9 C, B H W)`` make it one plain ``(9C, BHW) @ (BHW, F)`` matmul, which
    measured faster than the same contraction as a convolution or over ``(BHW, 9C)`` patches.
    """
    _, height, width, channels = x.shape
    padded = jnp.pad(x.transpose(3, 0, 1, 2), ((0, 0), (0, 0), (1, 1), (1, 1)))  # (C,B,H+2,W+2)
    patches = jnp.stack(
        [padded[:, :, dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    )  # (9, C, B, H, W)
    grad_kernel = patches.reshape(9 * channels, -1) @ grad.reshape(-1, grad.shape[-1])
    return grad_kernel.reshape(3, 3, channels, -1)


@_kernel_gradient.def_vmap
def _vmap_kernel_gradient(axis_size, in_batched, x, grad):
    """One run at a time: batched, the patches' layout cost a transpose as large as the matmul."""
    x, grad = (
        a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
        for a, batched in zip((x, grad), in_batched, strict=True)
    )
    return jax.lax.map(lambda pair: _kernel_gradient(*pair), (x, grad)), True


def _conv3x3_backward(residuals, grad):
    x, kernel = residuals
    # d/dx: correlation with the spatially flipped kernel, input/output channels swapped
    grad_x = _conv(grad, jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    return grad_x, _kernel_gradient(x, grad)


conv3x3.defvjp(_conv3x3_forward, _conv3x3_backward)


class Conv3x3(nn.Module):
    """A 3x3, stride-1, zero-padded convolution with bias (``conv3x3``); kernel ``(3, 3, C, F)``.

    The orthogonal initialiser treats the kernel as ``(9 C, F)``, as for a dense layer over the
    flattened 3x3 neighbourhood. ``precision="bf16"`` convolves with bf16 operands and fp32
    accumulation (``mixed_precision.conv3x3``); the parameters are the same either way.
    """

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.orthogonal(np.sqrt(2))
    precision: str = FLOAT32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", self.kernel_init, (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        conv = conv3x3 if check_precision(self.precision) == FLOAT32 else mixed_precision.conv3x3
        return conv(x, kernel) + bias


def dense(
    features: int, kernel_init: nn.initializers.Initializer, precision: str = FLOAT32
) -> nn.Dense:
    """A ``flax.linen.Dense`` layer (created inside a compact ``__call__``, so it keeps flax's
    automatic name ``Dense_<i>``) whose matmul is bf16-operand / fp32-accumulate when
    ``precision="bf16"`` (``mixed_precision.dot_general``); float32 is flax's own Dense."""
    if check_precision(precision) == FLOAT32:
        return nn.Dense(features, kernel_init=kernel_init)
    return nn.Dense(features, kernel_init=kernel_init, dot_general=mixed_precision.dot_general)


class ActorCritic(nn.Module):
    """Preference-conditioned actor and vector critic.

    Attributes:
        num_actions: size of the discrete action space.
        num_objectives: ``K``; the critic predicts one value per objective.
        conv_features: channels of each 3x3 conv layer of the trunk.
        trunk_features: width of the dense layer after the trunk.
        head_features: hidden width of the actor and critic heads (2 dense layers each).
        precision: ``"float32"`` or ``"bf16"``: the convolutions after the first and every
            dense layer multiply bf16 operands with fp32 accumulation (``mixed_precision``);
            parameters, activations and outputs stay float32, the parameter tree is the same.
        preference_input: how ``w`` enters besides the heads' concatenation
            (``PREFERENCE_INPUTS``): "planes", the thesis' ``K`` constant planes; "weighted",
            those plus one plane holding each cell's item value ``sum_k w_k items_k`` (needs
            ``item_channels``); "scaled", "weighted" with each item plane ``k`` scaled by
            ``w_k`` in place (an objective of weight 0 is not seen at all); "film", those plus FiLM (Perez et al., 2018) of every conv and
            the dense trunk: features scaled by ``1 + gamma(w)`` and shifted by ``beta(w)``.
        item_channels: ``(first, stop)`` of the observation's item planes, one per objective
            (the gathering grids': ``GatheringEnv.item_channels``); for "weighted" and
            "scaled".
        egocentric: see the grid re-centred on the agent (``egocentric_view``) instead of as
            it is (the thesis); the trunk then convolves a ``(2H - 1, 2W - 1)`` grid.
        agent_channel: the observation's agent plane (``GatheringEnv.agent_channel``); for
            ``egocentric`` and ``mask_no_ops``.
        mask_no_ops: give the actions that would leave the agent in place probability 0
            (``no_op_actions``; needs ``free_channel``, ``agent_channel`` and
            ``item_channels``).
        free_channel: the observation's free plane (``GatheringEnv.free_channel``).
    """

    num_actions: int
    num_objectives: int
    conv_features: Sequence[int] = (32, 32)
    trunk_features: int = 128
    head_features: int = 128
    precision: str = FLOAT32
    preference_input: str = "planes"
    item_channels: tuple[int, int] | None = None
    egocentric: bool = False
    agent_channel: int | None = None
    mask_no_ops: bool = False
    free_channel: int | None = None

    @nn.compact
    def __call__(self, obs: jax.Array, preference: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch_shape = obs.shape[:-3]
        no_op = None
        if self.mask_no_ops:  # from the grid as it is, before any re-centring
            no_op = no_op_actions(obs, self.free_channel, self.agent_channel, self.item_channels)
        if self.egocentric:  # before the constant planes, which stay constant everywhere
            obs = egocentric_view(obs, self.agent_channel)
        preference_input = check_preference_input(self.preference_input)
        values_plane = None
        if preference_input in (WEIGHTED, SCALED):
            values_plane = item_values(obs, preference, self.item_channels)
        if preference_input == SCALED:
            obs = scale_items(obs, preference, self.item_channels)
        x = augment(obs, preference)
        if values_plane is not None:
            x = jnp.concatenate([x, values_plane], -1)
        x = x.reshape(-1, *x.shape[-3:])
        w = preference.reshape(-1, preference.shape[-1])
        film = self.preference_input == FILM
        for i, features in enumerate(self.conv_features):
            # the first conv stays float32: it contracts only 9 (C + K) = 54-72 inputs per
            # output, too few for bf16 to pay for the casts (measured no faster)
            x = Conv3x3(features, precision=FLOAT32 if i == 0 else self.precision)(x)
            x = nn.relu(modulate(x, w, f"film_conv_{i}") if film else x)
        x = x.reshape(x.shape[0], -1)
        ortho = nn.initializers.orthogonal
        x = dense(self.trunk_features, ortho(np.sqrt(2)), self.precision)(x)
        x = nn.relu(modulate(x, w, "film_trunk") if film else x)
        logits, values = heads(
            x, w, self.num_actions, self.num_objectives, self.head_features, self.precision
        )
        logits = logits.reshape(*batch_shape, self.num_actions)
        if no_op is not None:
            logits = mask_logits(logits, no_op)
        return (
            logits,
            values.reshape(*batch_shape, self.num_objectives),
        )


PLANES, WEIGHTED, SCALED, FILM = "planes", "weighted", "scaled", "film"
PREFERENCE_INPUTS = (PLANES, WEIGHTED, SCALED, FILM)


def check_preference_input(value: str, name: str = "preference_input") -> str:
    """``value`` if it is one of ``PREFERENCE_INPUTS``, else ``ValueError`` listing them."""
    if value not in PREFERENCE_INPUTS:
        raise ValueError(f"{name} must be one of {', '.join(PREFERENCE_INPUTS)}, got {value!r}")
    return value


def item_values(
    obs: jax.Array, preference: jax.Array, item_channels: tuple[int, int] | None
) -> jax.Array:
    """One plane ``(..., H, W, 1)``: the scalarised value ``sum_k w_k items_k`` of the item in
    each cell, from the item planes ``obs[..., first:stop]`` (one per objective).

    Why: at preference ``w`` the scalarised task depends on the items only through these
    values (collecting an item of objective ``k`` yields ``e_k``, worth ``w_k``), so the plane
    shows the policy directly what each cell is worth, which the constant planes leave the
    convolutions to compute by multiplying two inputs (something ReLU layers do poorly)."""
    if item_channels is None:
        raise ValueError('preference_input "weighted" needs the observation\'s item planes')
    first, stop = item_channels
    items = obs[..., first:stop]
    weights = preference[..., None, None, :].astype(items.dtype)
    return (items * weights).sum(-1, keepdims=True)


def scale_items(
    obs: jax.Array, preference: jax.Array, item_channels: tuple[int, int] | None
) -> jax.Array:
    """``obs (..., H, W, C)`` with each item plane ``obs[..., first + k]`` multiplied by ``w_k``
    (``preference (..., K)``); the other planes unchanged.

    Why: on the gathering grids an item never blocks a route (a collect steps into its cell),
    so at ``w`` the scalarised task sees the items only through their values ``w_k``; the raw
    planes also show every item as worth collecting, a "collect what is near" shortcut that a
    policy learns first (docs/results/ablation: at [1, 0] the policy collects about four of
    the six worthless items). Scaled, an objective of weight 0 is not seen at all, and at any
    other ``w`` each plane still tells its objective apart for the vector critic."""
    if item_channels is None:
        raise ValueError('preference_input "scaled" needs the observation\'s item planes')
    first, stop = item_channels
    weights = preference[..., None, None, :].astype(obs.dtype)
    return jnp.concatenate(
        [obs[..., :first], obs[..., first:stop] * weights, obs[..., stop:]], axis=-1
    )


def egocentric_view(obs: jax.Array, agent_channel: int | None) -> jax.Array:
    """The grid re-centred on the agent: ``obs (..., H, W, C)`` -> ``(..., 2H - 1, 2W - 1, C)``
    with the agent's cell at the centre ``(H - 1, W - 1)`` and every cell of the grid at its
    offset from the agent; cells beyond the border are 0 in every plane (so their "free"
    plane reads as a wall). The agent's cell is the one-hot plane ``obs[..., agent_channel]``.

    Why: seen as it is, the grid makes the policy learn "an item up and to the left" once per
    agent position (the dense layer after the convolutions ties each feature to a cell); seen
    from the agent it is one pattern, wherever the agent stands. Every cell stays in view.

    The shift is two contractions with one-hot shift matrices, no gather: ``rows[b, i, h]``
    is 1 where row ``h`` of the grid lands on row ``i`` of the view for example ``b``.
    """
    if agent_channel is None:
        raise ValueError("egocentric needs the observation's agent plane (a gathering grid)")
    height, width = obs.shape[-3], obs.shape[-2]
    agent = obs[..., agent_channel]  # (..., H, W) one-hot

    def shifts(n: int) -> np.ndarray:
        """``(n, 2n - 1, n)``: ``[p, i, h] = 1`` iff grid index ``h`` is view index ``i`` when
        the agent stands at ``p`` (``h = i + p - (n - 1)``)."""
        p, i, h = np.ogrid[:n, : 2 * n - 1, :n]
        return (h == i + p - (n - 1)).astype(np.float32)

    rows = jnp.einsum("...p,pih->...ih", agent.sum(-1), shifts(height).astype(obs.dtype))
    cols = jnp.einsum("...q,qjw->...jw", agent.sum(-2), shifts(width).astype(obs.dtype))
    return jnp.einsum("...ih,...hwc,...jw->...ijc", rows, obs, cols)


def no_op_actions(
    obs: jax.Array, free_channel: int | None, agent_channel: int | None, item_channels
) -> jax.Array:
    """Which of the gathering grids' 8 actions would leave the agent where it is: ``obs (...,
    H, W, C)`` -> ``(..., 8)`` bool. Moves 0-3 (up, down, left, right) go nowhere into a wall,
    the border or an item; collects 4-7 towards the same directions go nowhere unless an item
    is there (``GatheringEnv.step``). So in each direction exactly one of the two moves the
    agent, or neither (a wall or the border).

    Each neighbour of the agent's cell is read as ``sum_{h, w} agent[h, w] x[h + dr, w + dc]``
    over the planes padded by one cell of zeros (beyond the border: no free cell, no item).
    """
    if free_channel is None or agent_channel is None or item_channels is None:
        raise ValueError("mask_no_ops needs the gathering grids' free, agent and item planes")
    height, width = obs.shape[-3], obs.shape[-2]
    agent = obs[..., agent_channel]
    first, stop = item_channels
    item = (obs[..., first:stop].sum(-1) > 0).astype(obs.dtype)
    free = obs[..., free_channel]
    pad = [(0, 0)] * (obs.ndim - 3) + [(1, 1), (1, 1)]
    free, item = jnp.pad(free, pad), jnp.pad(item, pad)

    def neighbour(plane: jax.Array, dr: int, dc: int) -> jax.Array:
        shifted = plane[..., 1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width]
        return (agent * shifted).sum((-2, -1)) > 0

    offsets = [(int(dr), int(dc)) for dr, dc in np.asarray(DIRECTIONS)]  # the env's own moves
    has_item = jnp.stack([neighbour(item, dr, dc) for dr, dc in offsets], -1)
    is_free = jnp.stack([neighbour(free, dr, dc) for dr, dc in offsets], -1)
    return jnp.concatenate([~is_free | has_item, ~has_item], -1)


def mask_logits(logits: jax.Array, masked: jax.Array) -> jax.Array:
    """``logits (..., A)`` with the ``masked (..., A)`` actions at a large negative value, so
    their probability is exactly 0 in float32 (a finite value, not -inf: the entropy's
    ``p log p`` stays 0 rather than NaN). Where every action is masked (an agent walled in on
    all four sides) the logits are left as they are."""
    masked = masked & ~masked.all(-1, keepdims=True)
    return jnp.where(masked, jnp.asarray(-1e9, logits.dtype), logits)


def modulate(x: jax.Array, w: jax.Array, name: str) -> jax.Array:
    """FiLM, called inside a compact ``__call__``: ``x * (1 + gamma) + beta`` with ``(gamma,
    beta) = Dense(2F)(w)`` per example; ``x (B, ..., F)``, ``w (B, K)``.

    The layer starts at zero (the identity: the network begins as the thesis' one) and is
    named, so that the other layers keep their automatic names (``layer_names``)."""
    features = x.shape[-1]
    film = nn.Dense(2 * features, kernel_init=nn.initializers.zeros_init(), name=name)(w)
    film = film.reshape(w.shape[0], *([1] * (x.ndim - 2)), 2 * features)
    gamma, beta = film[..., :features], film[..., features:]
    return x * (1.0 + gamma) + beta


def heads(
    x: jax.Array,
    w: jax.Array,
    num_actions: int,
    num_objectives: int,
    features: int,
    precision: str = FLOAT32,
) -> tuple[jax.Array, jax.Array]:
    """The actor and vector-critic heads both networks share, called inside a module's
    compact ``__call__``: the trunk's features ``x (B, F)`` with the raw preference ``w (B, K)``
    concatenated again, then two dense layers each -> ``logits (B, A)``, ``values (B, K)``.
    ``precision``: the dense layers' (``dense``)."""
    ortho = nn.initializers.orthogonal
    x = jnp.concatenate([x, w], axis=-1)
    a = nn.relu(dense(features, ortho(np.sqrt(2)), precision)(x))
    logits = dense(num_actions, ortho(0.01), precision)(a)
    v = nn.relu(dense(features, ortho(np.sqrt(2)), precision)(x))
    values = dense(num_objectives, ortho(1.0), precision)(v)
    return logits, values


class MLPActorCritic(nn.Module):
    """The same actor and vector critic over vector observations (MO-Gymnasium's ``Box``
    spaces): the observation, scaled to ``[-1, 1]`` by its space's bounds, concatenated with
    the preference, through a dense trunk, then the shared ``heads``.

    Shapes: ``obs (..., D)``, ``preference (..., K)`` -> ``logits (..., A)``, ``values (..., K)``;
    with a ``gaussian`` head (continuous actions of dimension ``A = num_actions``) the first
    output is ``(mean (..., A), log_std (..., A))`` instead of the logits
    (``action_distribution`` turns either into its distribution).

    Attributes:
        observation_low, observation_high: ``(D,)`` bounds of the observation space.
        mlp_features: widths of the dense trunk's layers.
        precision: ``"float32"`` or ``"bf16"`` (every dense layer's matmul, as ``ActorCritic``).
        gaussian: ``None`` for discrete actions, else how the actor's output layer (the same
            layer, ``2 A`` wide with a state-dependent std) parameterises a Gaussian; a
            state-independent log-std is the parameter ``log_std (A,)``.
        normalize_observations: standardise the observation by running statistics, the
            variables ``OBS_STATS/{mean, var, count}`` (not trained: the trainer updates them,
            ``update_observation_stats``) and clip it to ``[-OBS_CLIP, OBS_CLIP]``, instead of
            scaling it by the space's bounds.
    """

    num_actions: int
    num_objectives: int
    observation_low: tuple[float, ...]
    observation_high: tuple[float, ...]
    mlp_features: Sequence[int] = (128, 128)
    head_features: int = 128
    precision: str = FLOAT32
    gaussian: GaussianHead | None = None
    normalize_observations: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, preference: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch_shape = obs.shape[:-1]
        if self.normalize_observations:
            x = self._standardise(obs.astype(jnp.float32))
        else:
            low = jnp.asarray(self.observation_low, jnp.float32)
            span = jnp.maximum(jnp.asarray(self.observation_high, jnp.float32) - low, 1e-6)
            x = 2.0 * (obs.astype(jnp.float32) - low) / span - 1.0
        x = x.reshape(-1, obs.shape[-1])
        w = preference.reshape(-1, preference.shape[-1])
        x = jnp.concatenate([x, w], axis=-1)  # the preference-augmented observation
        for features in self.mlp_features:
            kernel_init = nn.initializers.orthogonal(np.sqrt(2))
            x = nn.relu(dense(features, kernel_init, self.precision)(x))
        state_dependent = self.gaussian is not None and self.gaussian.state_dependent_std
        outputs = self.num_actions * (2 if state_dependent else 1)
        logits, values = heads(
            x, w, outputs, self.num_objectives, self.head_features, self.precision
        )
        values = values.reshape(*batch_shape, self.num_objectives)
        if self.gaussian is None:
            return logits.reshape(*batch_shape, self.num_actions), values
        mean = logits[:, : self.num_actions]
        if state_dependent:
            log_std = jnp.clip(
                logits[:, self.num_actions :] + self.gaussian.log_std_init,
                *GaussianHead.LOG_STD_BOUNDS,
            )
        else:
            init = nn.initializers.constant(self.gaussian.log_std_init)
            log_std = jnp.broadcast_to(self.param("log_std", init, (self.num_actions,)), mean.shape)
        shape = (*batch_shape, self.num_actions)
        return (mean.reshape(shape), log_std.reshape(shape)), values

    def _standardise(self, obs: jax.Array) -> jax.Array:
        """``obs (..., D)`` standardised by the ``OBS_STATS`` variables (constants to the
        gradient) and clipped to ``[-OBS_CLIP, OBS_CLIP]``."""
        size = (obs.shape[-1],)
        mean = self.variable(OBS_STATS, "mean", lambda: jnp.zeros(size, jnp.float32)).value
        var = self.variable(OBS_STATS, "var", lambda: jnp.ones(size, jnp.float32)).value
        # the count only matters to update_observation_stats; 1e-4 as Gymnasium's wrapper
        self.variable(OBS_STATS, "count", lambda: jnp.asarray(1e-4, jnp.float32))
        mean, var = jax.lax.stop_gradient(mean), jax.lax.stop_gradient(var)
        return jnp.clip((obs - mean) / jnp.sqrt(var + 1e-8), -OBS_CLIP, OBS_CLIP)


# the variable collection of the observation statistics (``MLPActorCritic``), and the clip of
# a standardised observation (CleanRL's ppo_continuous_action, after Gymnasium's wrapper)
OBS_STATS = "obs_stats"
OBS_CLIP = 10.0


def update_observation_stats(variables: dict, obs: jax.Array) -> dict:
    """``variables`` with the running mean and variance of ``OBS_STATS`` updated by the batch
    ``obs (..., D)`` (Chan et al.'s parallel update, as Gymnasium's ``RunningMeanStd``); as
    they are for a network that does not normalise its observations."""
    if OBS_STATS not in variables:
        return variables
    stats = variables[OBS_STATS]
    batch = obs.reshape(-1, obs.shape[-1]).astype(jnp.float32)
    count = batch.shape[0]
    delta = batch.mean(0) - stats["mean"]
    total = stats["count"] + count
    m2 = (
        stats["var"] * stats["count"]
        + batch.var(0) * count
        + delta**2 * stats["count"] * count / total
    )
    updated = {"mean": stats["mean"] + delta * count / total, "var": m2 / total, "count": total}
    return {**variables, OBS_STATS: updated}


def action_distribution(network: nn.Module, dist_params) -> Distribution:
    """The action distribution of a network's first output ``dist_params``: ``Categorical``
    of the logits ``(..., A)``, or for a ``gaussian`` head the ``DiagGaussian`` of ``(mean,
    log_std)``."""
    head = getattr(network, "gaussian", None)
    if head is None:
        return Categorical(dist_params)
    return head.distribution(*dist_params)


HEAD_ROLES = ("actor_hidden", "actor_output", "critic_hidden", "critic_output")


def layer_names(network: ActorCritic | MLPActorCritic) -> dict[str, str]:
    """The parameter-tree name of each dense layer by its role: ``"trunk"`` (the CNN's dense
    layer) or ``"trunk_0"``, ``"trunk_1"``, ... (the MLP's), then the heads' ``HEAD_ROLES``.

    The layers keep flax's automatic names (``Dense_<creation index>``): they are the names
    every checkpoint stores, and flax derives each layer's initialisation key from its name,
    so naming them explicitly would change every seed's initial parameters. Code that edits a
    layer asks this function instead of spelling the automatic name.
    """
    if isinstance(network, MLPActorCritic):
        trunk = {f"trunk_{i}": f"Dense_{i}" for i in range(len(network.mlp_features))}
    else:
        trunk = {"trunk": "Dense_0"}
    first = len(trunk)
    heads = {role: f"Dense_{first + i}" for i, role in enumerate(HEAD_ROLES)}
    return trunk | heads


def init_params(network: nn.Module, key: jax.Array, obs_shape: tuple[int, ...]) -> dict:
    """Initialise parameters for one network (call once per seed, then stack: vmapping the
    orthogonal initialiser was seen to hang under jit).

    One compiled call (``_init``, cached per network and shape): run op by op, flax's
    initialisation took ~5 s of ``PPO.init``. The parameters are the same values either way
    (``tests/test_mixed_precision.py`` checks it)."""
    obs = jnp.zeros((1, *obs_shape), jnp.float32)
    w = jnp.full((1, network.num_objectives), 1.0 / network.num_objectives, jnp.float32)
    return _init(network, key, obs, w)


@partial(jax.jit, static_argnames="network")
def _init(network: nn.Module, key: jax.Array, obs: jax.Array, preference: jax.Array) -> dict:
    return network.init(key, obs, preference)


def make_network(config: PPOConfig, env) -> ActorCritic | MLPActorCritic:
    """The network ``config`` describes for ``env``: the CNN actor-critic for grid
    observations ``(H, W, C)``, the MLP one for vector observations ``(D,)`` (whose bounds
    ``env.observation_low/high`` scale the input). ``env`` is a JAX environment or a
    ``HostEnvSpec``: anything with ``observation_shape``, ``num_actions``, ``num_objectives``.

    An environment with a non-empty ``action_shape`` ``(A,)`` has continuous actions (then
    ``num_actions`` is ``A``): the MLP gets a Gaussian head from the config's
    ``squash_actions``, ``log_std_init`` and ``state_dependent_std``. Continuous actions and
    ``normalize_observations`` are for vector observations only."""
    continuous = bool(tuple(getattr(env, "action_shape", ())))
    gaussian = None
    if continuous:
        gaussian = GaussianHead(
            squash=config.squash_actions,
            log_std_init=float(config.log_std_init),
            state_dependent_std=config.state_dependent_std,
        )
    if config.egocentric and getattr(env, "agent_channel", None) is None:
        raise ValueError(
            "egocentric needs a grid observation with an agent plane (the gathering grids); "
            f"this environment observes {tuple(env.observation_shape)}"
        )
    if config.mask_no_ops and getattr(env, "free_channel", None) is None:
        raise ValueError(
            "mask_no_ops needs the gathering grids' observation (free, agent and item planes); "
            f"this environment observes {tuple(env.observation_shape)}"
        )
    if len(env.observation_shape) == 1:
        return MLPActorCritic(
            num_actions=env.num_actions,
            num_objectives=env.num_objectives,
            observation_low=tuple(float(v) for v in env.observation_low),
            observation_high=tuple(float(v) for v in env.observation_high),
            mlp_features=tuple(config.mlp_features),
            head_features=config.head_features,
            precision=config.precision,
            gaussian=gaussian,
            normalize_observations=config.normalize_observations,
        )
    if continuous or config.normalize_observations:
        raise ValueError(
            "continuous actions and normalize_observations need vector observations (the MLP "
            f"network); this environment observes a grid {tuple(env.observation_shape)}"
        )
    return ActorCritic(
        num_actions=env.num_actions,
        num_objectives=env.num_objectives,
        conv_features=tuple(config.conv_features),
        trunk_features=config.trunk_features,
        head_features=config.head_features,
        precision=config.precision,
        preference_input=config.preference_input,
        item_channels=getattr(env, "item_channels", None),
        egocentric=config.egocentric,
        agent_channel=getattr(env, "agent_channel", None),
        mask_no_ops=config.mask_no_ops,
        free_channel=getattr(env, "free_channel", None),
    )
