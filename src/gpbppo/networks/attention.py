"""Self-attention over a grid's cells (``PPOConfig.attention_layers``, docs/spec.md §3.6): the
blocks the grid network can insert between its convolutions and its dense trunk, so that every
cell's features can depend on every other cell's in one layer.

Shapes: ``x (B, H, W, F)`` -> ``(B, H, W, F)``; ``F`` divisible by ``heads``. Over an
egocentric view ``x (B, 2H - 1, 2W - 1, F)`` with the agent's plane ``(B, H, W)``.

Why: on the gathering grids the choice between two routes depends on items far apart (which
cluster of valuable items is worth the walk, and what lies on the way), while a 3x3 convolution
relates only neighbours. Attention relates any two cells directly, by what they hold and
(through a learned bias per head and offset) by how far apart they are. Measured: two blocks on
the preset ``aligned`` fit the imitation's training states better but stop at the same ceiling
as the convolutions alone (docs/results/ablation/imitation.md), at 0.36x the training speed
(benchmarks/preset_throughput.py), so no preset takes them.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.mixed_precision import FLOAT32
from gpbppo.networks.grid_inputs import recentre, uncentre
from gpbppo.networks.layers import dense


def relative_offsets(height: int, width: int) -> np.ndarray:
    """``(H W, H W)`` int: the index into a ``(2H - 1) x (2W - 1)`` table of the offset
    ``(row_j - row_i, col_j - col_i)`` from cell ``i`` to cell ``j`` (cells in row-major order)."""
    rows, cols = np.divmod(np.arange(height * width), width)
    d_row = rows[None, :] - rows[:, None] + height - 1
    d_col = cols[None, :] - cols[:, None] + width - 1
    return d_row * (2 * width - 1) + d_col


class CellAttention(nn.Module):
    """One pre-norm transformer block over the cells of a grid: multi-head self-attention with
    a learned bias per head and relative offset (Shaw et al., 2018; the Swin / T5 form), then
    a two-layer ReLU MLP twice as wide, each added to its input.

    Both residual branches end in a zero-initialised dense layer, so a block starts as the
    identity and a network with it starts as the one without it (the layers before and after
    keep their names and initial values: ``ActorCritic`` creates the block as a named
    submodule).

    Attributes:
        heads: attention heads; must divide the features ``F``.
        precision: the dense layers' (``layers.dense``): "float32" or "bf16".
    """

    heads: int = 4
    precision: str = FLOAT32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        batch, height, width, features = x.shape
        if features % self.heads:
            raise ValueError(f"attention over {features} features needs heads dividing it")
        size = features // self.heads
        cells = height * width
        tokens = x.reshape(batch, cells, features)
        y = nn.LayerNorm(name="norm_attention")(tokens)
        qkv = dense(3 * features, nn.initializers.lecun_normal(), self.precision)(y)
        q, k, v = jnp.split(qkv.reshape(batch, cells, 3 * self.heads, size), 3, axis=2)
        table = self.param(
            "offset_bias",
            nn.initializers.zeros_init(),
            ((2 * height - 1) * (2 * width - 1), self.heads),
        )
        bias = table[relative_offsets(height, width)]  # (N, N, heads)
        scores = jnp.einsum("bihd,bjhd->bhij", q, k) / np.sqrt(size)
        weights = jax.nn.softmax(scores + bias.transpose(2, 0, 1)[None], axis=-1)
        attended = jnp.einsum("bhij,bjhd->bihd", weights, v).reshape(batch, cells, features)
        zeros = nn.initializers.zeros_init()
        tokens = tokens + dense(features, zeros, self.precision)(attended)
        y = nn.LayerNorm(name="norm_mlp")(tokens)
        y = nn.relu(dense(2 * features, nn.initializers.lecun_normal(), self.precision)(y))
        tokens = tokens + dense(features, zeros, self.precision)(y)
        return tokens.reshape(batch, height, width, features)


class GridAttention(nn.Module):
    """``layers`` ``CellAttention`` blocks (``block_<i>``) over a grid's features.

    Over the egocentric view (``agent`` given: the agent's one-hot plane of the grid as it is)
    they attend over the grid's own ``H W`` cells only, read back out of the view
    (``uncentre``), and what they add goes back into it (``recentre``): the cells beyond the
    border hold nothing to attend to, and there are about 4 times as many of them (225 cells of
    view against 64 on gather-2obj, and attention costs the square of the cells).

    Attributes:
        layers: blocks, one after another.
        heads, precision: each block's (``CellAttention``).
    """

    layers: int
    heads: int = 4
    precision: str = FLOAT32

    @nn.compact
    def __call__(self, x: jax.Array, agent: jax.Array | None = None) -> jax.Array:
        blocks = [
            CellAttention(self.heads, self.precision, name=f"block_{i}") for i in range(self.layers)
        ]
        grid = x if agent is None else uncentre(x, agent)
        attended = grid
        for block in blocks:
            attended = block(attended)
        return attended if agent is None else x + recentre(attended - grid, agent)


__all__ = ["CellAttention", "GridAttention", "relative_offsets"]
