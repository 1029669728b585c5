"""Preferences over objectives (docs/spec.md §2): validation, training samplers, evaluation grids.

A preference is a ``(K,)`` vector on the simplex (``w_i >= 0``, ``sum w = 1``). Anything else is
a ``ValueError`` at the API boundary: preferences are never silently renormalised.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import combinations

import jax
import jax.numpy as jnp
import numpy as np

SIMPLEX_TOL = 1e-6
# the thesis' three training granularities (docs/spec.md §2)
SAMPLINGS = ("float", "0.05", "0.1")
# beyond the thesis: "corners:P" mixes Dirichlet(1) with the K corners (one-hot preferences);
# "dirichlet:A" is Dirichlet(A, ..., A), A > 1 drawing the inside of the simplex more often
CORNERS = "corners"
DIRICHLET = "dirichlet"

# the selected preferences of the thesis' comparison (docs/spec.md §4.2)
SELECTED_PREFERENCES: dict[int, tuple[tuple[float, ...], ...]] = {
    2: (
        (1.0, 0.0),
        (0.9, 0.1),
        (0.7, 0.3),
        (0.53, 0.47),
        (0.5, 0.5),
        (0.45, 0.55),
        (0.33, 0.67),
        (0.2, 0.8),
        (0.15, 0.85),
        (0.0, 1.0),
    ),
    3: (
        (1.0, 0.0, 0.0),
        (0.0, 0.25, 0.75),
        (0.1, 0.2, 0.7),
        (0.66, 0.32, 0.02),
        (0.04, 0.92, 0.04),
        (0.5, 0.0, 0.5),
        (0.25, 0.5, 0.25),
        (0.33, 0.33, 0.34),
    ),
}


def validate_preference(
    preference: Sequence[float] | np.ndarray,
    num_objectives: int | None = None,
    name: str = "preference",
) -> np.ndarray:
    """Check ``preference`` is a point of the simplex and return it as ``(K,)`` float32.

    Raises ``ValueError`` naming what is wrong (length, non-finite, negative, sum).
    """
    try:
        w = np.asarray(preference, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} {preference!r} is not a vector of numbers") from err
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"{name} must be a 1-D vector, got shape {w.shape}")
    if num_objectives is not None and w.size != num_objectives:
        raise ValueError(
            f"{name} {w.tolist()} has {w.size} entries but the environment has "
            f"{num_objectives} objectives"
        )
    if not np.isfinite(w).all():
        raise ValueError(f"{name} {w.tolist()} contains NaN or infinity")
    if (w < 0).any():
        raise ValueError(f"{name} {w.tolist()} has negative entries; weights must be >= 0")
    if abs(w.sum() - 1.0) > SIMPLEX_TOL:
        raise ValueError(
            f"{name} {w.tolist()} sums to {w.sum():.6g}; weights must sum to 1 "
            f"(within {SIMPLEX_TOL:g})"
        )
    return w.astype(np.float32)


def parse_preference(text: str, num_objectives: int | None = None) -> np.ndarray:
    """Parse ``"0.7,0.3"`` into a validated ``(K,)`` preference."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError as err:
        raise ValueError(
            f"preference {text!r} is not a comma-separated list of numbers (e.g. 0.7,0.3)"
        ) from err
    return validate_preference(values, num_objectives)


def simplex_grid(num_objectives: int, step: float) -> np.ndarray:
    """All simplex points whose entries are multiples of ``step``: ``(P, K)`` float32.

    ``P = C(m + K - 1, K - 1)`` with ``m = 1 / step``: 101 points for K=2 and 5151 for K=3 at
    step 0.01 (the thesis reports 5131 for K=3, an enumeration slip). Ordered lexicographically
    with the first weight descending, so K=2 runs [1,0], [0.99,0.01], ..., [0,1].
    """
    m = round(1.0 / step)
    if m < 1 or abs(m * step - 1.0) > 1e-9:
        raise ValueError(f"grid step must divide 1 (e.g. 0.1, 0.05, 0.01), got {step}")
    if num_objectives < 1:
        raise ValueError(f"num_objectives must be >= 1, got {num_objectives}")
    # stars and bars: choose K-1 bar positions among m + K - 1 slots
    points = []
    for bars in combinations(range(m + num_objectives - 1), num_objectives - 1):
        edges = (-1, *bars, m + num_objectives - 1)
        points.append([edges[i + 1] - edges[i] - 1 for i in range(num_objectives)])
    counts = np.array(points, dtype=np.int64)
    counts = counts[np.lexsort(tuple(-counts[:, k] for k in reversed(range(num_objectives))))]
    return (counts / m).astype(np.float32)


def evaluation_grid(num_objectives: int) -> np.ndarray:
    """The 0.01 evaluation grid of docs/spec.md §2: ``(101, 2)`` or ``(5151, 3)``."""
    return simplex_grid(num_objectives, 0.01)


def sample_dirichlet(
    key: jax.Array, num_objectives: int, shape: tuple[int, ...] = (), concentration: float = 1.0
) -> jax.Array:
    """Samples of Dirichlet(A, ..., A) ``(*shape, K)``, ``A = concentration``: uniform on the
    simplex at 1 (the thesis'), drawn towards its centre above 1, towards its corners below."""
    alpha = jnp.full((num_objectives,), concentration, jnp.float32)
    return jax.random.dirichlet(key, alpha, shape)


def sample_grid(key: jax.Array, grid: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """Uniform samples over the rows of a simplex ``grid`` ``(P, K)``: ``(*shape, K)``."""
    index = jax.random.randint(key, shape, 0, grid.shape[0])
    return grid[index]


def _parameter(sampling: str, family: str) -> float | None:
    """The number after ``family:`` in ``sampling`` (NaN where it is not a number); None
    where ``sampling`` is not of that family."""
    if not isinstance(sampling, str) or not sampling.startswith(family + ":"):
        return None
    try:
        return float(sampling[len(family) + 1 :])
    except ValueError:
        return float("nan")


def corner_probability(sampling: str) -> float | None:
    """``P`` of a ``"corners:P"`` sampling (a number in [0, 1]); None for any other text.
    ``ValueError`` for a ``corners:`` sampling whose ``P`` is not such a number."""
    p = _parameter(sampling, CORNERS)
    if p is not None and not 0.0 <= p <= 1.0:  # NaN fails too
        raise ValueError(
            f"sampling {sampling!r}: the corner probability P of corners:P must be a number in "
            "[0, 1] (e.g. corners:0.2)"
        )
    return p


def dirichlet_concentration(sampling: str) -> float | None:
    """``A`` of a ``"dirichlet:A"`` sampling (a finite number > 0); None for any other text.
    ``ValueError`` for a ``dirichlet:`` sampling whose ``A`` is not such a number."""
    a = _parameter(sampling, DIRICHLET)
    if a is not None and not 0.0 < a < float("inf"):  # NaN fails too
        raise ValueError(
            f"sampling {sampling!r}: the concentration A of dirichlet:A must be a number > 0 "
            "(e.g. dirichlet:2)"
        )
    return a


def validate_sampling(sampling: str, name: str = "sampling") -> str:
    """``sampling`` if it names a training distribution, else ``ValueError`` listing them."""
    if sampling in SAMPLINGS or corner_probability(sampling) is not None:
        return sampling
    if dirichlet_concentration(sampling) is not None:  # raises on a bad A, as corners on P
        return sampling
    raise ValueError(
        f"{name} must be one of {', '.join(SAMPLINGS)}, {CORNERS}:P (P in [0, 1]) or "
        f"{DIRICHLET}:A (A > 0), got {sampling!r}"
    )


def sample_with_corners(
    key: jax.Array, num_objectives: int, probability: float, shape: tuple[int, ...] = ()
) -> jax.Array:
    """``(*shape, K)``: each draw a uniformly chosen corner ``e_k`` with ``probability``, else
    Dirichlet(1). Why: at a corner the off-preference items are worth exactly nothing, the
    case a preference-agnostic policy gets most wrong, and Dirichlet(1) almost never draws it."""
    mix_key, corner_key, dirichlet_key = jax.random.split(key, 3)
    corner = jax.nn.one_hot(
        jax.random.randint(corner_key, shape, 0, num_objectives), num_objectives
    )
    inner = sample_dirichlet(dirichlet_key, num_objectives, shape)
    at_corner = jax.random.bernoulli(mix_key, probability, shape)[..., None]
    return jnp.where(at_corner, corner, inner)


def make_sampler(
    sampling: str, num_objectives: int
) -> Callable[[jax.Array, tuple[int, ...]], jax.Array]:
    """A pure ``sample(key, shape) -> (*shape, K)`` for a training distribution.

    ``"float"``: Dirichlet(1); ``"0.05"`` / ``"0.1"``: uniform over that simplex grid;
    ``"corners:P"``: a corner with probability ``P``, else Dirichlet(1); ``"dirichlet:A"``:
    Dirichlet(A, ..., A).
    """
    validate_sampling(sampling)
    if sampling == "float":
        return lambda key, shape=(): sample_dirichlet(key, num_objectives, shape)
    if sampling in ("0.05", "0.1"):
        grid = jnp.asarray(simplex_grid(num_objectives, float(sampling)))
        return lambda key, shape=(): sample_grid(key, grid, shape)
    a = dirichlet_concentration(sampling)
    if a is not None:
        return lambda key, shape=(): sample_dirichlet(key, num_objectives, shape, a)
    p = corner_probability(sampling)
    return lambda key, shape=(): sample_with_corners(key, num_objectives, p, shape)


def scalarize(vector, preference):
    """Linear scalarisation ``w . x`` over the last axis: ``(..., K), (..., K) -> (...)``,
    broadcasting the leading axes.

    The one scalarisation of the package, for NumPy arrays (NumPy out) and JAX arrays or
    tracers (JAX out): the product summed over the last axis, the trainer's expression, and
    not a matrix product, which rounds differently in about one result in five (BLAS fuses
    multiply-adds; so may XLA inside a jitted program).
    """
    return (vector * preference).sum(-1)


def format_preference(preference: Sequence[float] | np.ndarray) -> str:
    """``[0.7, 0.3]`` -> ``"[0.7,0.3]"``: each entry with at most 4 significant digits, no
    spaces. The one way a preference is written for people (CLI output, reports, figure
    labels); vectors over the objectives (rewards, ratios) are written the same way."""
    return "[" + ",".join(f"{float(v):.4g}" for v in np.asarray(preference)) + "]"
