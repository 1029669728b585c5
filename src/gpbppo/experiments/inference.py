"""How well a GPB policy recovers an expert's preference from demonstrations (issue 8).

Demonstrations are recorded at known preferences by (a) the GPB policy itself and (b)
independently trained standard-PPO policies; the GPB policy infers each expert's preference
from 1, 2, 5, 10, 50 episodes. Writes ``inference.csv`` (one row per source, preference and
number of episodes) and ``inference.json``.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from tqdm.auto import tqdm

from gpbppo.alignment.demos import record_demonstrations
from gpbppo.alignment.infer import (
    episode_log_likelihoods,
    preference_error,
    refine,
    summarise,
)
from gpbppo.evaluation.rollout import evaluate
from gpbppo.policy import Policy
from gpbppo.preferences import SELECTED_PREFERENCES, scalarize, simplex_grid
from gpbppo.results_io import write_csv, write_json

DEMO_COUNTS = (1, 2, 5, 10, 50)


def _add_utility_ratios(
    gpb: Policy, rows: list[dict], estimates: list, episodes: int, key: jax.Array
) -> None:
    """Set ``row["utility_ratio"]``: mean over blocks of ``w . F(w_hat) / w . F(w)``."""
    points = np.concatenate([np.concatenate([w[None], found]) for w, found in estimates])
    unique, inverse = np.unique(np.round(points, 6), axis=0, return_inverse=True)
    unique = unique / unique.sum(1, keepdims=True)  # exact simplex points after rounding
    objectives = evaluate(gpb, unique, episodes, key).objective_rewards.mean(1)  # (U, K)
    at = objectives[inverse.reshape(-1)]
    start = 0
    for row, (w, found) in zip(rows, estimates, strict=True):
        truth, got = at[start], at[start + 1 : start + 1 + len(found)]
        start += 1 + len(found)
        own, best = scalarize(got, w), scalarize(truth, w)  # (blocks,), ()
        row["utility_ratio"] = float(own.mean() / best) if best > 0 else None


def inference(
    gpb: Policy,
    baselines: dict[tuple, Policy] | None,
    out: Path,
    counts: tuple[int, ...] = DEMO_COUNTS,
    episodes: int | None = None,
    max_blocks: int = 10,
    seed: int = 0,
    grid_step: float = 0.01,
    utility_episodes: int = 200,
    progress: bool = False,
) -> list[dict]:
    """Inference error against the number of demonstration episodes.

    For each source and preference, ``episodes`` (default ``max(counts)``) episodes are
    recorded once; for ``n`` in ``counts`` the estimate is made from up to ``max_blocks``
    disjoint blocks of ``n`` consecutive episodes, and the error is ``preference_error``
    (total-variation distance) to the true preference, mean and standard error over blocks.
    Preferences: those of ``baselines`` (the standard-PPO experts), else the selected ones.
    The search is the default of ``infer_preference`` (coarse to fine from 0.05 for three
    objectives).
    """
    k = gpb.num_objectives
    episodes = max(counts) if episodes is None else episodes
    if any(n < 1 or n > episodes for n in counts):
        raise ValueError(f"every count must be in 1..{episodes} (the episodes), got {counts}")
    prefs = [tuple(p) for p in (baselines or {})] or list(SELECTED_PREFERENCES[k])
    sources = [("gpb", w, gpb) for w in prefs] + [
        ("ppo", w, p) for w, p in (baselines or {}).items()
    ]
    coarse_step = 0.05 if k >= 3 and grid_step < 0.05 else None
    grid = simplex_grid(k, coarse_step or grid_step)
    key = jax.random.PRNGKey(seed)
    rows, estimates = [], []
    for i, (source, w, expert) in enumerate(tqdm(sources, disable=not progress, desc="infer")):
        w = np.asarray(w, np.float32)
        demos = record_demonstrations(expert, w, episodes, jax.random.fold_in(key, i))
        table = episode_log_likelihoods(gpb, demos, grid)  # (E, P), once per expert
        for n in counts:
            errors, stds, radii, covered, found = [], [], [], [], []
            for b in range(min(max_blocks, episodes // n)):
                block = np.arange(b * n, (b + 1) * n)
                if coarse_step is None:
                    est = summarise(grid, table[block].sum(0), n, n * demos.actions.shape[1])
                else:
                    est = refine(
                        gpb, demos.subset(block), grid, table[block].sum(0), coarse_step, grid_step
                    )
                err = preference_error(est.preference, w)
                found.append(est.preference)
                errors.append(err)
                stds.append(float(np.linalg.norm(est.std)))
                radii.append(est.credible_radius)
                covered.append(err <= est.credible_radius + 1e-6)
            errors = np.asarray(errors)
            rows.append(
                {
                    "source": source,
                    "preference": [round(float(v), 6) for v in w],
                    "demos": n,
                    "blocks": len(errors),
                    "error_mean": float(errors.mean()),
                    "error_se": float(errors.std(ddof=1) / np.sqrt(len(errors)))
                    if len(errors) > 1
                    else 0.0,
                    "error_max": float(errors.max()),
                    "posterior_std": float(np.mean(stds)),
                    "credible_radius": float(np.mean(radii)),
                    "within_credible": float(np.mean(covered)),
                }
            )
            estimates.append((w, np.asarray(found)))
    _add_utility_ratios(
        gpb, rows, estimates, utility_episodes, jax.random.fold_in(key, len(sources))
    )
    write_csv(Path(out) / "inference.csv", rows)
    summary = {
        "protocol": "inference",
        "env_id": gpb.env_id,
        "symmetry": gpb.config.symmetry,
        "gpb_checkpoint": str(gpb.meta.get("file", "in-memory")),
        "ppo_checkpoints": {
            str(list(p)): str(pol.meta.get("file", "in-memory"))
            for p, pol in (baselines or {}).items()
        },
        "episodes": episodes,
        "counts": list(counts),
        "max_blocks": max_blocks,
        "seed": seed,
        "grid_step": grid_step,
        "coarse_step": coarse_step,
        "error": "total-variation distance ||w_hat - w||_1 / 2",
        "utility_episodes": utility_episodes,
        "mean_error": {
            source: {
                str(n): float(
                    np.mean(
                        [r["error_mean"] for r in rows if r["source"] == source and r["demos"] == n]
                    )
                )
                for n in counts
            }
            for source in sorted({r["source"] for r in rows})
        },
    }
    write_json(Path(out) / "inference.json", summary)
    return rows
