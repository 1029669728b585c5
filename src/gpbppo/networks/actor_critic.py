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

from gpbppo.distributions import Categorical, Distribution, GaussianHead
from gpbppo.mixed_precision import FLOAT32
from gpbppo.networks.attention import GridAttention
from gpbppo.networks.grid_inputs import (
    SCALED,
    WEIGHTED,
    augment,
    check_preference_input,
    direction_groups,
    egocentric_view,
    item_values,
    mask_logits,
    no_op_actions,
    scale_items,
    space_to_depth,
)
from gpbppo.networks.layers import Conv3x3, dense, heads, modulate
from gpbppo.networks.symmetry import (
    NONE,
    action_permutation,
    average_outputs,
    check_symmetric_env,
    group,
)

if TYPE_CHECKING:  # annotations only: the config's package imports this module
    from gpbppo.ppo.config import PPOConfig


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
            ``w_k`` in place (an objective of weight 0 is not seen at all).
        film: FiLM (Perez et al., 2018) of every conv and the dense trunk by ``w``, on top of
            any ``preference_input``: features scaled by ``1 + gamma(w)`` and shifted by
            ``beta(w)`` before the ReLU (zero-initialised, so it starts as the network
            without it).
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
        direction_logits: one logit per direction, shared by the actions that go that way
            (``direction_groups``: a move and a collect), so the actor head has 4 outputs on
            the gathering grids; needs ``mask_no_ops``, which leaves one of each pair, and
            ``action_directions``. Without it the pair's two logits let the mask show the
            policy the items its input hides.
        space_to_depth: ``b``: each ``b x b`` patch of the (re-centred) grid folded into the
            channels before the trunk (``grid_inputs.space_to_depth``), so the convolutions
            and the dense trunk see ``b * b`` times fewer cells; 1 (the thesis): none.
        attention_layers: self-attention blocks over the cells (``attention.GridAttention``,
            the submodule ``attention``) between the last convolution and the dense trunk;
            each starts as the identity. 0 (the thesis): none.
        attention_heads: heads of each block; must divide ``conv_features[-1]``.
        symmetry: average the outputs over the grid's symmetries (``symmetry.SYMMETRIES``:
            "none", the thesis; "flips"; "dihedral"), which makes the network equivariant with
            the same parameters: the copies of the grid ride in the batch, ``|G|`` times the
            compute. Needs ``action_directions``.
        action_directions: ``(drow, dcol)`` of each action, ``(0, 0)`` for one without a
            direction (``GatheringEnv.action_directions``): how the symmetries move actions.
    """

    num_actions: int
    num_objectives: int
    conv_features: Sequence[int] = (32, 32)
    trunk_features: int = 128
    head_features: int = 128
    precision: str = FLOAT32
    preference_input: str = "planes"
    film: bool = False
    item_channels: tuple[int, int] | None = None
    egocentric: bool = False
    agent_channel: int | None = None
    mask_no_ops: bool = False
    free_channel: int | None = None
    direction_logits: bool = False
    space_to_depth: int = 1
    attention_layers: int = 0
    attention_heads: int = 4
    symmetry: str = NONE
    action_directions: tuple[tuple[int, int], ...] | None = None

    @nn.compact
    def __call__(self, obs: jax.Array, preference: jax.Array) -> tuple[jax.Array, jax.Array]:
        no_op = None
        if self.mask_no_ops:  # from the grid as it is, before any re-centring
            no_op = no_op_actions(obs, self.free_channel, self.agent_channel, self.item_channels)
        elements = group(self.symmetry, *obs.shape[-3:-1])
        if len(elements) > 1:  # one pass over the G mapped grids (G, ..., H, W, C)
            obs = jnp.stack([g.grid(obs) for g in elements])
            preference = jnp.broadcast_to(preference, (len(elements), *preference.shape))
        batch_shape = obs.shape[:-3]
        agent = None  # the agent's plane (B, H, W) where attention reads the grid's own cells
        if self.egocentric:  # before the constant planes, which stay constant everywhere
            if self.attention_layers and self.space_to_depth == 1:
                agent = obs[..., self.agent_channel].reshape(-1, *obs.shape[-3:-1])
            obs = egocentric_view(obs, self.agent_channel)
        preference_input = check_preference_input(self.preference_input)
        values_plane = None
        if preference_input in (WEIGHTED, SCALED):
            values_plane = item_values(obs, preference, self.item_channels)
        if preference_input == SCALED:
            obs = scale_items(obs, preference, self.item_channels)
        # the cells fold before the constant planes join, which need no copy per folded cell
        x = augment(space_to_depth(obs, self.space_to_depth), preference)
        if values_plane is not None:
            x = jnp.concatenate([x, space_to_depth(values_plane, self.space_to_depth)], -1)
        x = x.reshape(-1, *x.shape[-3:])
        w = preference.reshape(-1, preference.shape[-1])
        film = self.film
        for i, features in enumerate(self.conv_features):
            # the first conv stays float32: it contracts only 9 (C + K) = 54-72 inputs per
            # output, too few for bf16 to pay for the casts (measured no faster)
            x = Conv3x3(features, precision=FLOAT32 if i == 0 else self.precision)(x)
            x = nn.relu(modulate(x, w, f"film_conv_{i}") if film else x)
        if self.attention_layers:
            attention = GridAttention(
                self.attention_layers, self.attention_heads, self.precision, name="attention"
            )
            x = attention(x, agent)
        x = x.reshape(x.shape[0], -1)
        ortho = nn.initializers.orthogonal
        x = dense(self.trunk_features, ortho(np.sqrt(2)), self.precision)(x)
        x = nn.relu(modulate(x, w, "film_trunk") if film else x)
        groups = None
        if self.direction_logits:
            if self.action_directions is None or not self.mask_no_ops:
                raise ValueError("direction_logits needs mask_no_ops and the actions' directions")
            groups = direction_groups(self.action_directions)
        num_logits = self.num_actions if groups is None else int(groups.max()) + 1
        logits, values = heads(
            x, w, num_logits, self.num_objectives, self.head_features, self.precision
        )
        if groups is not None:  # each action reads its direction's logit
            logits = logits[..., groups]
        logits = logits.reshape(*batch_shape, self.num_actions)
        values = values.reshape(*batch_shape, self.num_objectives)
        if len(elements) > 1:
            if self.action_directions is None:
                raise ValueError(f"symmetry {self.symmetry!r} needs the actions' directions")
            permutations = np.stack(
                [action_permutation(g, self.action_directions) for g in elements]
            )
            logits, values = average_outputs(logits, values, permutations)
        if no_op is not None:  # the mask is equivariant: apply it once, after the average
            logits = mask_logits(logits, no_op)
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


def make_network(config: PPOConfig, env, env_params=None) -> ActorCritic | MLPActorCritic:
    """The network ``config`` describes for ``env``: the CNN actor-critic for grid
    observations ``(H, W, C)``, the MLP one for vector observations ``(D,)`` (whose bounds
    ``env.observation_low/high`` scale the input). ``env`` is a JAX environment or a
    ``HostEnvSpec``: anything with ``observation_shape``, ``num_actions``, ``num_objectives``.

    An environment with a non-empty ``action_shape`` ``(A,)`` has continuous actions (then
    ``num_actions`` is ``A``): the MLP gets a Gaussian head from the config's
    ``squash_actions``, ``log_std_init`` and ``state_dependent_std``. Continuous actions and
    ``normalize_observations`` are for vector observations only. ``env_params``, where given,
    lets it refuse a ``symmetry`` the layout's walls do not have."""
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
    if config.direction_logits and not config.mask_no_ops:
        raise ValueError(
            "direction_logits shares one logit between a direction's move and collect: it "
            "needs mask_no_ops, which leaves one of the two (without the mask half of each "
            "direction's probability would go to an action that goes nowhere)"
        )
    if config.direction_logits and getattr(env, "action_directions", None) is None:
        raise ValueError(
            "direction_logits needs actions with directions (the gathering grids); this "
            f"environment has {env.num_actions} actions without"
        )
    if config.film and len(env.observation_shape) == 1:
        raise ValueError(
            "film modulates the grid network's convolutions; this environment observes "
            f"vectors {tuple(env.observation_shape)}"
        )
    if config.attention_layers and len(env.observation_shape) == 1:
        raise ValueError(
            f"attention_layers={config.attention_layers} attends over a grid's cells; this "
            f"environment observes vectors {tuple(env.observation_shape)}"
        )
    if config.space_to_depth > 1 and len(env.observation_shape) == 1:
        raise ValueError(
            f"space_to_depth={config.space_to_depth} needs a grid observation; this "
            f"environment observes vectors {tuple(env.observation_shape)}"
        )
    check_symmetric_env(config.symmetry, env, env_params, "symmetry")
    directions = getattr(env, "action_directions", None)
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
        film=config.film,
        item_channels=getattr(env, "item_channels", None),
        egocentric=config.egocentric,
        agent_channel=getattr(env, "agent_channel", None),
        mask_no_ops=config.mask_no_ops,
        free_channel=getattr(env, "free_channel", None),
        direction_logits=config.direction_logits,
        space_to_depth=config.space_to_depth,
        attention_layers=config.attention_layers,
        attention_heads=config.attention_heads,
        symmetry=config.symmetry,
        action_directions=directions,
    )
