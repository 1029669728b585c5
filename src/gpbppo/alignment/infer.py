"""Inferring an expert's preference from demonstrations with a preference-conditioned policy.

``pi(a | s, w)`` is a likelihood for ``w``: the log-likelihood of the demonstrations is
``l(w) = sum_{episodes, steps} log pi(a_t | s_t, w)``. It is evaluated for every point of a
simplex grid in one compiled program (preferences vmapped, in chunks that bound memory); the
estimate is the grid point of maximum likelihood, and its uncertainty is the normalised
likelihood over the grid (the posterior under a uniform prior on the grid points).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.alignment.demos import Demonstrations, load_demonstrations, policy_observations
from gpbppo.envs.registry import canonical_id
from gpbppo.policy import Policy
from gpbppo.preferences import simplex_grid, validate_preference

CREDIBLE_MASS = 0.9


def preference_error(estimate, truth) -> float:
    """Total-variation distance ``||estimate - truth||_1 / 2`` between two preferences:
    the preference mass put on the wrong objectives (``|w1 - w1'|`` for two objectives)."""
    return float(0.5 * np.abs(np.asarray(estimate) - np.asarray(truth)).sum())


@dataclass(frozen=True)
class PreferenceEstimate:
    """The preference inferred from demonstrations.

    Attributes:
        preference: ``(K,)`` the maximum-likelihood grid point.
        grid: ``(P, K)`` the candidate preferences.
        log_likelihood: ``(P,)`` total log-likelihood of the demonstrations at each candidate.
        posterior: ``(P,)`` normalised likelihood (uniform prior over the grid).
        mean: ``(K,)`` posterior mean; ``std``: ``(K,)`` posterior standard deviation.
        credible_size: number of fine-grid points in the smallest set of 90% posterior mass.
        credible_radius: the largest ``preference_error`` from the estimate inside that set.
        num_episodes, num_transitions: how much evidence was used.
    """

    preference: np.ndarray
    grid: np.ndarray
    log_likelihood: np.ndarray
    posterior: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    credible_size: int
    credible_radius: float
    num_episodes: int
    num_transitions: int

    def to_dict(self) -> dict:
        """The summary (not the grid) as JSON-ready values."""
        return {
            "preference": [round(float(v), 6) for v in self.preference],
            "posterior_mean": [round(float(v), 6) for v in self.mean],
            "posterior_std": [round(float(v), 6) for v in self.std],
            "credible_mass": CREDIBLE_MASS,
            "credible_size": self.credible_size,
            "credible_radius": round(self.credible_radius, 6),
            "grid_points": int(len(self.grid)),
            "max_log_likelihood": float(self.log_likelihood.max()),
            "num_episodes": self.num_episodes,
            "num_transitions": self.num_transitions,
        }


def summarise(
    grid: np.ndarray,
    log_likelihood: np.ndarray,
    num_episodes: int,
    num_transitions: int,
    cell_weights: np.ndarray | None = None,
) -> PreferenceEstimate:
    """The estimate and its uncertainty from a log-likelihood ``(P,)`` over ``grid (P, K)``.

    ``cell_weights (P,)``: how many fine-grid points each candidate stands for (1 for all by
    default; a coarse point left unrefined stands for its whole cell). The posterior is
    uniform over fine-grid points, so a candidate's mass is its weight times its likelihood.
    """
    grid = np.asarray(grid, np.float64)
    ll = np.asarray(log_likelihood, np.float64)
    cells = np.ones(len(grid)) if cell_weights is None else np.asarray(cell_weights, np.float64)
    best = int(np.argmax(ll))
    posterior = cells * np.exp(ll - ll[best])
    posterior /= posterior.sum()
    mean = posterior @ grid
    std = np.sqrt(np.maximum(posterior @ (grid - mean) ** 2, 0.0))
    order = np.argsort(-ll, kind="stable")  # highest likelihood (density) first
    count = int(np.searchsorted(np.cumsum(posterior[order]), CREDIBLE_MASS) + 1)
    count = min(count, len(grid))
    size = int(round(cells[order[:count]].sum()))
    inside = grid[order[:count]]
    radius = float(0.5 * np.abs(inside - grid[best]).sum(1).max())
    return PreferenceEstimate(
        preference=grid[best].astype(np.float32),
        grid=grid.astype(np.float32),
        log_likelihood=ll,
        posterior=posterior,
        mean=mean,
        std=std,
        credible_size=size,
        credible_radius=radius,
        num_episodes=num_episodes,
        num_transitions=num_transitions,
    )


@partial(jax.jit, static_argnames=("network", "chunk"))
def _log_likelihood_table(network, chunk, params, observations, actions, mask, grid):
    """Log-likelihood of each episode at each candidate: ``(P, E)``.

    ``observations (E, T, H, W, C)``, ``actions (E, T)``, ``mask (E, T)``, ``grid (P, K)``
    with ``P`` a multiple of ``chunk``; ``chunk`` candidates are vmapped at a time.
    """
    num_episodes, steps = actions.shape
    obs = observations.reshape(num_episodes * steps, *observations.shape[2:])
    flat_actions = actions.reshape(-1)

    def at(preference):  # (K,) -> (E,)
        w = jnp.broadcast_to(preference, (obs.shape[0], preference.shape[0]))
        logits, _ = network.apply(params, obs, w)
        logp = jax.nn.log_softmax(logits)
        taken = jnp.take_along_axis(logp, flat_actions[:, None], axis=1)[:, 0]
        return jnp.where(mask.reshape(-1), taken, 0.0).reshape(num_episodes, steps).sum(1)

    chunks = grid.reshape(-1, chunk, grid.shape[-1])
    return jax.lax.map(jax.vmap(at), chunks).reshape(grid.shape[0], num_episodes)


def episode_log_likelihoods(
    policy: Policy,
    demos: Demonstrations,
    grid: np.ndarray,
    batch_transitions: int = 16384,
) -> np.ndarray:
    """``(E, P)``: the log-likelihood of each demonstration episode at each candidate.

    Log-likelihoods add over episodes, so any subset's total is a sum of rows. About
    ``batch_transitions`` (candidate, transition) pairs go through the network at once.
    """
    if canonical_id(demos.env_id) != canonical_id(policy.env_id):
        raise ValueError(
            f"demonstrations are from {demos.env_id} but the policy was trained on {policy.env_id}"
        )
    grid = np.atleast_2d(np.asarray(grid, np.float32))
    for w in grid:
        validate_preference(w, policy.num_objectives, name="candidate preference")
    transitions = demos.actions.size
    chunk = int(max(1, min(len(grid), batch_transitions // transitions)))
    padded = -(-len(grid) // chunk) * chunk
    candidates = np.concatenate([grid, np.repeat(grid[-1:], padded - len(grid), axis=0)])
    table = _log_likelihood_table(
        policy.network,
        chunk,
        policy.params,
        jnp.asarray(policy_observations(policy, demos.observations)),
        jnp.asarray(demos.actions),
        jnp.asarray(demos.mask),
        jnp.asarray(candidates),
    )
    return np.asarray(table, np.float64)[: len(grid)].T


def _near(grid: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Rows of ``grid (P, K)`` within L-infinity distance ``radius`` of any of ``centres``."""
    distance = np.abs(grid[:, None, :] - centres[None, :, :]).max(-1).min(1)
    return grid[distance <= radius + 1e-6]


def refine_candidates(
    coarse_grid: np.ndarray,
    coarse_log_likelihood: np.ndarray,
    coarse_step: float,
    grid_step: float,
    keep: int = 10,
) -> np.ndarray:
    """The points of the ``grid_step`` grid worth evaluating after a coarse pass: every fine
    point within one coarse cell (L-infinity ``coarse_step``) of the ``keep`` most likely
    coarse points."""
    order = np.argsort(-np.asarray(coarse_log_likelihood), kind="stable")[:keep]
    fine = simplex_grid(coarse_grid.shape[1], grid_step)
    return _near(fine, coarse_grid[order], coarse_step)


def infer_preference(
    policy: Policy,
    demos: Demonstrations | str | Path,
    grid_step: float = 0.01,
    coarse_step: float | str | None = "auto",
    grid: np.ndarray | None = None,
) -> PreferenceEstimate:
    """The maximum-likelihood preference of the expert who produced ``demos``.

    Candidates are the simplex points whose entries are multiples of ``grid_step`` (101 for
    two objectives, 5151 for three at 0.01), or the rows of ``grid``. The cost is one forward
    pass per (candidate, transition), so with ``coarse_step`` the search is coarse to fine:
    the ``coarse_step`` grid first, then the fine points within one coarse cell of the best
    coarse points (see ``refine_candidates``); the posterior is normalised over the fine
    points evaluated. ``"auto"``: 0.05 for three or more objectives, none (every fine point)
    for two. ``demos`` may be a demonstrations file's path.
    """
    if not isinstance(demos, Demonstrations):
        demos = load_demonstrations(demos)
    k = policy.num_objectives
    if grid is not None:
        table = episode_log_likelihoods(policy, demos, grid)
        return summarise(grid, table.sum(0), demos.num_episodes, demos.num_transitions)
    if coarse_step == "auto":
        coarse_step = 0.05 if k >= 3 and grid_step < 0.05 else None
    if coarse_step is None:
        grid = simplex_grid(k, grid_step)
        table = episode_log_likelihoods(policy, demos, grid)
        return summarise(grid, table.sum(0), demos.num_episodes, demos.num_transitions)
    ratio = coarse_step / grid_step
    if coarse_step <= grid_step or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(
            f"coarse_step must be a multiple of grid_step larger than it, got {coarse_step} "
            f"and {grid_step}"
        )
    coarse = simplex_grid(k, coarse_step)
    coarse_ll = episode_log_likelihoods(policy, demos, coarse).sum(0)
    return refine(policy, demos, coarse, coarse_ll, coarse_step, grid_step)


def refine(
    policy: Policy,
    demos: Demonstrations,
    coarse_grid: np.ndarray,
    coarse_log_likelihood: np.ndarray,
    coarse_step: float,
    grid_step: float,
) -> PreferenceEstimate:
    """The fine pass of a coarse-to-fine search, given the coarse pass' log-likelihood.

    The candidates are the refined fine points (one cell each) and the coarse points outside
    the refined area, each standing for the ``(coarse_step / grid_step) ** (K - 1)`` fine
    points of its cell: the posterior keeps the mass of the unrefined simplex.
    """
    fine = refine_candidates(coarse_grid, coarse_log_likelihood, coarse_step, grid_step)
    # pad to a multiple of 64 candidates: few distinct shapes, few compiles
    padded = -(-len(fine) // 64) * 64
    rows = np.concatenate([fine, np.repeat(fine[:1], padded - len(fine), 0)])
    table = episode_log_likelihoods(policy, demos, rows)[:, : len(fine)]
    covered = np.abs(coarse_grid[:, None, :] - fine[None]).max(-1).min(1) <= coarse_step - 1e-6
    outside = ~covered  # coarse points whose cell was not refined
    cell = round(coarse_step / grid_step) ** (coarse_grid.shape[1] - 1)
    return summarise(
        np.concatenate([fine, coarse_grid[outside]]),
        np.concatenate([table.sum(0), np.asarray(coarse_log_likelihood)[outside]]),
        demos.num_episodes,
        demos.num_transitions,
        cell_weights=np.concatenate([np.ones(len(fine)), np.full(outside.sum(), cell)]),
    )
