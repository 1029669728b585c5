"""The GPB PPO networks (docs/spec.md §3), one module per concern:

- ``actor_critic``: the CNN actor-critic over the preference-augmented grid and its MLP twin
  over vector observations, their parameters (``init_params``, ``layer_names``) and
  ``make_network``, which builds the one a config describes for an environment;
- ``grid_inputs``: what the grid network sees: the thesis' preference planes, the other ways
  ``w`` enters (``PREFERENCE_INPUTS``), the egocentric view and the no-op action mask;
- ``layers``: the 3x3 convolution with its own gradient and batching rules, dense layers,
  FiLM and the heads both networks share;
- ``attention``: self-attention over the grid's cells, which the grid network can insert
  between its convolutions and its dense trunk;
- ``symmetry``: the grid's symmetries and how they move actions, over which the grid network
  can average its outputs (equivariant by construction).

Imports flow ``layers``, ``grid_inputs``, ``symmetry`` -> ``attention`` -> ``actor_critic``; the names below
are the public interface (``from gpbppo.networks import make_network``); each module's
docstring gives its shapes.
"""

from gpbppo.networks.actor_critic import (
    HEAD_ROLES,
    OBS_CLIP,
    OBS_STATS,
    ActorCritic,
    MLPActorCritic,
    action_distribution,
    init_params,
    layer_names,
    make_network,
    update_observation_stats,
)
from gpbppo.networks.attention import CellAttention, GridAttention, relative_offsets
from gpbppo.networks.grid_inputs import (
    PLANES,
    PREFERENCE_INPUTS,
    SCALED,
    WEIGHTED,
    augment,
    check_preference_input,
    direction_groups,
    egocentric_view,
    item_values,
    mask_logits,
    no_op_actions,
    recentre,
    scale_items,
    space_to_depth,
    uncentre,
)
from gpbppo.networks.layers import Conv3x3, conv3x3, dense, heads, modulate
from gpbppo.networks.symmetry import (
    SYMMETRIES,
    GridMap,
    action_permutation,
    check_symmetric_env,
    check_symmetry,
    group,
    invariant_layout,
    map_samples,
)

__all__ = [
    "HEAD_ROLES",
    "OBS_CLIP",
    "OBS_STATS",
    "PLANES",
    "PREFERENCE_INPUTS",
    "SCALED",
    "SYMMETRIES",
    "WEIGHTED",
    "ActorCritic",
    "CellAttention",
    "Conv3x3",
    "GridAttention",
    "GridMap",
    "MLPActorCritic",
    "action_distribution",
    "action_permutation",
    "augment",
    "check_preference_input",
    "check_symmetric_env",
    "check_symmetry",
    "conv3x3",
    "dense",
    "direction_groups",
    "egocentric_view",
    "group",
    "heads",
    "init_params",
    "invariant_layout",
    "item_values",
    "layer_names",
    "make_network",
    "map_samples",
    "mask_logits",
    "modulate",
    "no_op_actions",
    "recentre",
    "relative_offsets",
    "scale_items",
    "space_to_depth",
    "uncentre",
    "update_observation_stats",
]
