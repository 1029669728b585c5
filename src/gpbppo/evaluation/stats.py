"""Statistics for comparing models over the same preferences (thesis Tables 5.4/5.5).

Pairwise comparisons are **paired t-tests over preferences** (each preference's mean return
under model A minus under model B), with 95% confidence intervals from the t distribution and
p-values corrected for multiple comparisons by **Holm's step-down method**.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy import stats


def describe(values: np.ndarray) -> dict:
    """N, mean, std (ddof=1), min and max of a 1-D sample."""
    values = np.asarray(values, float)
    return {
        "N": int(values.size),
        "mean": float(values.mean()),
        "std": float(values.std(ddof=1)) if values.size > 1 else 0.0,
        "min": float(values.min()),
        "max": float(values.max()),
    }


def holm(p_values) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (monotone, capped at 1)."""
    p = np.asarray(p_values, float)
    order = np.argsort(p)
    m = len(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adjusted[i] = min(1.0, running)
    return adjusted


def paired_comparisons(samples: dict[str, np.ndarray], confidence: float = 0.95) -> list[dict]:
    """All pairwise paired comparisons of equally long samples (one value per preference).

    Each row: A, B, mean difference (A - B), standard error, CI, t, raw and Holm p-value.
    """
    rows = []
    for a, b in combinations(samples, 2):
        diff = np.asarray(samples[a], float) - np.asarray(samples[b], float)
        n = diff.size
        mean = diff.mean()
        se = diff.std(ddof=1) / np.sqrt(n)
        if se == 0:
            t_stat, p = (0.0, 1.0) if mean == 0 else (np.inf * np.sign(mean), 0.0)
        else:
            t_stat = mean / se
            p = 2 * stats.t.sf(abs(t_stat), n - 1)
        half = stats.t.ppf(0.5 + confidence / 2, n - 1) * se
        rows.append(
            {
                "A": a,
                "B": b,
                "mean_difference": float(mean),
                "std_error": float(se),
                "ci_low": float(mean - half),
                "ci_high": float(mean + half),
                "t": float(t_stat),
                "p_value": float(p),
            }
        )
    for row, adjusted in zip(rows, holm([r["p_value"] for r in rows]), strict=True):
        row["p_holm"] = float(adjusted)
    return rows
