"""Multi-objective performance indicators over a set of mean objective-reward vectors.

All functions take points ``(N, K)`` where larger is better on every objective (rewards).
"""

from __future__ import annotations

import numpy as np

from gpbppo.preferences import scalarize


def pareto_mask(points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the points not dominated by any other (duplicates are all kept)."""
    points = np.asarray(points, float)
    geq = (points[:, None, :] >= points[None, :, :]).all(-1)  # geq[i, j]: i >= j everywhere
    gt = (points[:, None, :] > points[None, :, :]).any(-1)
    dominated = (geq & gt).any(0)  # some i dominates j
    return ~dominated


def hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """Volume dominated by ``points`` and bounded below by ``reference`` (pymoo's exact HV).

    pymoo minimises, so the rewards are negated, as MORL-Baselines does.
    """
    from pymoo.indicators.hv import HV

    points = np.asarray(points, float)
    reference = np.asarray(reference, float)
    inside = (points > reference).all(-1)
    if not inside.any():
        return 0.0
    return float(HV(ref_point=-reference)(-points[inside]))


def expected_utility(points: np.ndarray, preferences: np.ndarray) -> float:
    """Mean over ``preferences (W, K)`` of the best linear utility ``max_i w . p_i``
    (MORL-Baselines' EUM)."""
    points = np.asarray(points, float)  # (N, K)
    preferences = np.asarray(preferences, float)  # (W, K)
    # in blocks of preferences: (W, N, K) products over the 5151-point grid are 640 MB
    best = [
        scalarize(points[None, :, :], preferences[i : i + 256, None, :]).max(1)  # (256,)
        for i in range(0, len(preferences), 256)
    ]
    return float(np.concatenate(best).mean())


def sparsity(points: np.ndarray) -> float:
    """Mean squared gap between neighbours of the Pareto front, per objective (MORL-Baselines'
    definition): ``sum_k sum_i (s_k[i] - s_k[i+1])^2 / (N - 1)`` over the sorted front."""
    front = np.unique(np.asarray(points, float)[pareto_mask(points)], axis=0)
    if len(front) < 2:
        return 0.0
    total = sum(np.sum(np.diff(np.sort(front[:, k])) ** 2) for k in range(front.shape[1]))
    return float(total / (len(front) - 1))


def cardinality(points: np.ndarray) -> int:
    """Number of distinct non-dominated points."""
    return int(len(np.unique(np.asarray(points, float)[pareto_mask(points)], axis=0)))
