"""The five evaluation protocols of docs/spec.md §4, each a function that writes results files.

Every function takes trained ``Policy`` objects, evaluates them in batched JAX programs, and
writes ``<out>/<protocol>.csv`` (one row per preference / model / step) plus
``<out>/<protocol>.json`` (config, checkpoints, seed, package version, summary figures).
Tables and figures are drawn from these files only (``experiments.report``, ``plots``).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.evaluation.metrics import cardinality, expected_utility, hypervolume, sparsity
from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
from gpbppo.evaluation.rollout import EpisodeResults, evaluate
from gpbppo.evaluation.scenarios import (
    LOOKAHEADS,
    draw_sequences,
    region_preferences,
    region_shift_episodes,
    shift_schedule,
    time_shift_rewards,
)
from gpbppo.evaluation.stats import describe, paired_comparisons
from gpbppo.policy import Policy
from gpbppo.preferences import SELECTED_PREFERENCES, evaluation_grid, scalarize
from gpbppo.reference import ceiling
from gpbppo.results_io import write_csv, write_json

# docs/spec.md §4.4 / §4.5 settings per number of objectives
TIME_SHIFT = {
    2: {"periods": (15, 10, 6), "horizon": 30},
    3: {"periods": (20, 10, 8), "horizon": 40},
}
REGION_SHIFT = {
    2: {"horizon": 30, "start": (0.5, 0.5)},
    3: {"horizon": 40, "start": (0.33, 0.33, 0.34)},
}


def _key(preference) -> tuple[float, ...]:
    """A hashable preference, rounded so float32 and float64 copies of one point match."""
    return tuple(round(float(v), 4) for v in preference)


def _by_preference(baselines: dict[tuple, Policy] | None) -> dict[tuple, Policy]:
    return {_key(p): policy for p, policy in (baselines or {}).items()}


def _source(policy: Policy) -> str:
    return str(policy.meta.get("file", "in-memory"))


# --------------------------------------------------------------------------- 1. front
def front(
    policy: Policy,
    out: Path,
    episodes: int = 100,
    seed: int = 0,
    progress: bool = False,
    results: EpisodeResults | None = None,
) -> dict:
    """Pareto front over the 0.01 grid: mean objective rewards per preference, hypervolume
    (reference point 0 on every objective), expected utility over the grid, sparsity.

    ``results``: the grid's episodes already evaluated (e.g. in blocks on several workers,
    ``evaluate(..., first_index=...)``); by default they are evaluated here.
    """
    k = policy.num_objectives
    prefs = evaluation_grid(k)
    if results is None:
        results = evaluate(policy, prefs, episodes, jax.random.PRNGKey(seed), progress=progress)
    means = results.objective_rewards.mean(1)  # (P, K)
    rows = [
        {
            "index": i,
            "preference": w.tolist(),
            "return_mean": float(results.returns[i].mean()),
            "return_std": float(results.returns[i].std()),
            "objective": means[i].tolist(),
        }
        for i, w in enumerate(prefs)
    ]
    write_csv(Path(out) / "front.csv", rows)
    reference = np.zeros(k)
    summary = {
        "protocol": "front",
        "env_id": policy.env_id,
        "symmetry": policy.config.symmetry,
        "checkpoint": _source(policy),
        "episodes": episodes,
        "seed": seed,
        "num_preferences": len(prefs),
        "reference_point": reference.tolist(),
        "hypervolume": hypervolume(means, reference),
        "expected_utility": expected_utility(means, prefs),
        "sparsity": sparsity(means),
        "cardinality": cardinality(means),
        "mean_return": float(results.returns.mean()),
    }
    write_json(Path(out) / "front.json", summary)
    return summary


# ------------------------------------------------------------------------- 2. compare
def _paired(policy: Policy, results: EpisodeResults, key: jax.Array) -> list[dict]:
    """``paired_summary`` of ``results`` against the optimum of its own episodes, without its
    ``preference`` (the rows keep the protocol's own), or one empty dict per preference off the
    gathering grids, where no optimum is defined."""
    optimum = evaluation_optimum(policy, results, key)
    if optimum is None:
        return [{} for _ in results.preferences]
    return [
        {name: value for name, value in row.items() if name != "preference"}
        for row in paired_summary(results, optimum)
    ]


def compare(
    gpb: Policy,
    baselines: dict[tuple, Policy] | None,
    out: Path,
    episodes: int = 1000,
    seed: int = 0,
    greedy: bool = False,
    rollout_improvement: bool = False,
) -> list[dict]:
    """GPB PPO vs standard PPO at the selected preferences: mean ± std of the return, and the
    paired fraction of the exact optimum of each method's own episodes; actions sampled, or
    every method's most likely action with ``greedy``, or every method's greedy policy improved
    by one step of rollout with ``rollout_improvement`` (``evaluation.planning``; both recorded
    in compare.json).

    ``baselines`` maps a preference tuple to the standard-PPO policy trained for it (optional).
    A standard-PPO run plays the episodes of index 0 (docs/spec.md §4.2), other layouts than
    GPB PPO's at that preference: each method is paired with the optimum of the episodes it
    played (``evaluation.paired``). Rows: ``preference``, ``method``, ``episodes``,
    ``return_mean``, ``return_std``, ``ceiling``, ``fraction_of_ceiling`` (docs/spec.md §5.2,
    measured on other layouts), then ``optimum_mean``, ``optimum_std``,
    ``fraction_of_optimum``, ``fraction_of_optimum_se``, ``items_mean`` and
    ``optimum_items_mean`` (``(K,)``: items of each objective collected by the policy and by the
    optimal plans).
    """
    k = gpb.num_objectives
    prefs = np.asarray(SELECTED_PREFERENCES[k], np.float32)
    key = jax.random.PRNGKey(seed)
    rows = []
    play = dict(greedy=greedy, rollout_improvement=rollout_improvement)
    gpb_results = evaluate(gpb, prefs, episodes, key, **play)
    gpb_paired = _paired(gpb, gpb_results, key)
    match = _by_preference(baselines)
    for i, w in enumerate(prefs):
        entries = [("gpb", gpb_results.returns[i], gpb_paired[i])]
        if _key(w) in match:
            ppo = match[_key(w)]
            ppo_results = evaluate(ppo, w[None], episodes, key, **play)
            entries.append(("ppo", ppo_results.returns[0], _paired(ppo, ppo_results, key)[0]))
        bound = ceiling(gpb.env_id, w)
        for method, returns, paired in entries:
            rows.append(
                {
                    "preference": w.tolist(),
                    "method": method,
                    "episodes": episodes,
                    "return_mean": float(returns.mean()),
                    "return_std": float(returns.std()),
                    "ceiling": bound,
                    "fraction_of_ceiling": None if bound is None else float(returns.mean() / bound),
                    **paired,
                }
            )
    write_csv(Path(out) / "compare.csv", rows)
    fractions: dict[str, list[float]] = {}
    for row in rows:
        if row.get("fraction_of_optimum") is not None:
            fractions.setdefault(row["method"], []).append(row["fraction_of_optimum"])
    write_json(
        Path(out) / "compare.json",
        {
            "protocol": "compare",
            "env_id": gpb.env_id,
            "symmetry": gpb.config.symmetry,
            "episodes": episodes,
            "seed": seed,
            "greedy": greedy,
            "rollout_improvement": rollout_improvement,
            "gpb_checkpoint": _source(gpb),
            "ppo_checkpoints": {str(list(p)): _source(pol) for p, pol in (baselines or {}).items()},
            "optimum": "the exact optimum of each method's own episodes (docs/spec.md §5.3); "
            "fraction_of_optimum: mean return / mean optimum over them, standard error by "
            "the delta method",
            "mean_fraction_of_optimum": {m: float(np.mean(f)) for m, f in fractions.items()},
        },
    )
    return rows


# --------------------------------------------------------------------- 3. granularity
def granularity(
    models: dict[str, Policy], out: Path, episodes: int = 100, seed: int = 0, progress: bool = False
) -> dict:
    """Models (e.g. float / 0.05 / 0.1 sampling) over the whole 0.01 grid: descriptives of the
    per-preference mean return and paired comparisons over preferences (Holm-corrected)."""
    k = next(iter(models.values())).num_objectives
    prefs = evaluation_grid(k)
    per_pref = {}
    rows = []
    for name, policy in models.items():
        res = evaluate(policy, prefs, episodes, jax.random.PRNGKey(seed), progress=progress)
        per_pref[name] = res.returns.mean(1)
        rows += [
            {
                "model": name,
                "index": i,
                "preference": w.tolist(),
                "return_mean": float(per_pref[name][i]),
                "return_std": float(res.returns[i].std()),
            }
            for i, w in enumerate(prefs)
        ]
    write_csv(Path(out) / "granularity.csv", rows)
    summary = {
        "protocol": "granularity",
        "symmetry": {name: model.config.symmetry for name, model in models.items()},
        "episodes": episodes,
        "seed": seed,
        "test": "paired t-test over preferences, Holm-corrected",
        "checkpoints": {name: _source(p) for name, p in models.items()},
        "descriptives": {name: describe(v) for name, v in per_pref.items()},
        "comparisons": paired_comparisons(per_pref) if len(per_pref) > 1 else [],
    }
    write_json(Path(out) / "granularity.json", summary)
    return summary


# ---------------------------------------------------------------------- 4. time shift
def time_shift(
    gpb: Policy,
    baselines: dict[tuple, Policy] | None,
    out: Path,
    episodes: int = 200,
    seed: int = 0,
    sequences: int = 3,
) -> list[dict]:
    """Preference changes every P steps; GPB conditions on it, standard PPO switches to the
    policy of the current preference. Rows: cumulative objective rewards and return per step."""
    k = gpb.num_objectives
    setting = TIME_SHIFT[k]
    horizon = setting["horizon"]
    candidates = np.asarray(SELECTED_PREFERENCES[k], np.float32)
    methods = {"gpb": (jax.tree.map(lambda p: p[None], gpb.params), None)}
    if baselines:
        match = _by_preference(baselines)
        missing = [list(c) for c in candidates if _key(c) not in match]
        if missing:
            raise ValueError(
                f"time shift needs a standard PPO run at every selected preference; "
                f"missing {missing}"
            )
        stack = jax.tree.map(
            lambda *xs: jnp.stack(xs), *[match[_key(c)].params for c in candidates]
        )
        methods["ppo"] = (stack, True)
    rows = []
    for period in setting["periods"]:
        length = -(-horizon // period)
        seqs = draw_sequences(candidates, length, sequences, seed=seed + period)
        for s, seq in enumerate(seqs):
            prefs, index = shift_schedule(seq, period, horizon)
            # index into the candidates for standard PPO's policy switch
            cand_index = np.array(
                [int(np.flatnonzero(np.isclose(candidates, w).all(1))[0]) for w in prefs]
            )
            for method, (params, switch) in methods.items():
                policy_index = cand_index if switch else np.zeros(horizon, int)
                rewards, _ = time_shift_rewards(
                    gpb.network,
                    params,
                    gpb.env,
                    gpb.env_params,
                    prefs,
                    policy_index,
                    episodes,
                    jax.random.PRNGKey(seed + s),
                )
                mean_rewards = rewards.mean(0)  # (T, K)
                returns = scalarize(rewards, prefs[None])  # (E, T)
                cum_obj = np.cumsum(mean_rewards, 0)
                cum_ret = np.cumsum(returns, 1)
                for t in range(horizon):
                    rows.append(
                        {
                            "period": period,
                            "sequence": s,
                            "method": method,
                            "step": t + 1,
                            "preference": prefs[t].tolist(),
                            "cumulative_objective": cum_obj[t].tolist(),
                            "cumulative_return": float(cum_ret[:, t].mean()),
                            "cumulative_return_std": float(cum_ret[:, t].std()),
                        }
                    )
    write_csv(Path(out) / "time_shift.csv", rows)
    write_json(
        Path(out) / "time_shift.json",
        {
            "protocol": "time_shift",
            "env_id": gpb.env_id,
            "symmetry": gpb.config.symmetry,
            "episodes": episodes,
            "seed": seed,
            "horizon": horizon,
            "periods": list(setting["periods"]),
            "sequences": sequences,
            "gpb_checkpoint": _source(gpb),
            "with_baselines": bool(baselines),
        },
    )
    return rows


# -------------------------------------------------------------------- 5. region shift
def region_shift(
    policy: Policy,
    out: Path,
    lookaheads=LOOKAHEADS,
    num_rollouts: int = 5,
    episodes: int = 200,
    seed: int = 0,
) -> list[dict]:
    """Region preferences with ``M`` look-ahead rollouts of ``L`` steps (docs/spec.md §4.5)."""
    k = policy.num_objectives
    setting = REGION_SHIFT[k]
    rows = []
    for length in lookaheads:
        res = region_shift_episodes(
            policy.network,
            policy.params,
            policy.env,
            policy.env_params,
            region_preferences(policy.env_id),
            np.asarray(setting["start"], np.float32),
            setting["horizon"],
            num_rollouts,
            length,
            episodes,
            jax.random.PRNGKey(seed),
        )
        row = {
            "L": length,
            "M": num_rollouts,
            "episodes": episodes,
            "objective": res.rewards.sum(1).mean(0).tolist(),
            "return_mean": float(res.returns.mean()),
            "return_std": float(res.returns.std()),
            "transitions": float(res.transitions.mean()),
            "distinct_preferences": res.distinct_preferences(),
        }
        region_rewards = res.region_rewards.mean(0)  # (R, K)
        ratios = res.collection_ratio()
        for r in range(region_rewards.shape[0]):
            row[f"region{r}_objective"] = region_rewards[r].tolist()
            row[f"region{r}_ratio"] = ratios[r].tolist()
        rows.append(row)
    write_csv(Path(out) / "region_shift.csv", rows)
    write_json(
        Path(out) / "region_shift.json",
        {
            "protocol": "region_shift",
            "env_id": policy.env_id,
            "symmetry": policy.config.symmetry,
            "episodes": episodes,
            "seed": seed,
            "horizon": setting["horizon"],
            "start_preference": list(setting["start"]),
            "num_rollouts": num_rollouts,
            "lookaheads": list(lookaheads),
            "checkpoint": _source(policy),
        },
    )
    return rows
