"""``gpbppo sweep``: a grid of config values x seeds, trained and evaluated as coarse tasks.

Every grid point is one config; its seeds are split into blocks of ``seeds_per_task`` runs,
and each block is one task: the runs trained as one vmapped program (``train_seeds``), then
each evaluated at the selected preferences (docs/spec.md §4.2). The task writes, per run,
``runs/<point>-seed<s>/`` (checkpoints, metrics) and ``eval.json``; the sweep collects them into
``sweep.csv`` (one row per run) and ``sweep.json`` (the grid, the backend, the tasks skipped
and failed). Results are the same whatever the backend: a task is the same program anywhere.
"""

from __future__ import annotations

import itertools
import json
import warnings
from pathlib import Path

import jax
import numpy as np

from gpbppo.envs.registry import canonical_id, make
from gpbppo.evaluation.rollout import evaluate
from gpbppo.files import atomic_write_text
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import SELECTED_PREFERENCES, format_preference
from gpbppo.reference import ceiling
from gpbppo.results_io import write_csv, write_json
from gpbppo.scale.runner import Task, run_tasks
from gpbppo.scale.study import plain

EVAL_FILE = "eval.json"


def point_name(values: dict) -> str:
    """``{"learning_rate": 0.001}`` -> ``"learning_rate=0.001"`` (``"default"`` if empty)."""
    return (
        ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items())
        or "default"
    )


def train_and_evaluate(
    config: dict,
    seeds: list[int],
    outs: list[str],
    episodes: int,
    eval_seed: int,
    preferences: list[list[float]] | None = None,
    progress: bool = False,
) -> list[dict]:
    """One task: train ``seeds`` of ``config`` in one program, evaluate each at
    ``preferences`` (default: the selected ones of docs/spec.md §4.2), write ``eval.json`` in
    each run directory; returns the rows. ``progress``: the training's progress bar (the
    sweep shows it for tasks run in its own process).

    On the gathering grids a row also pairs every episode with the exact optimum of its layout
    (``evaluation.paired``): per preference the paired fraction of the optimum, its standard
    error, the mean items of each objective collected and those up to the last item of value
    (``items_to_last_gain``); ``mean_fraction`` and ``min_fraction`` over the preferences."""
    from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
    from gpbppo.training import train_seeds

    cfg = PPOConfig.from_dict(config)
    policies = train_seeds(cfg, seeds, [Path(o) / "run" for o in outs], progress=progress)
    k = policies[0].num_objectives
    prefs = np.asarray(preferences or SELECTED_PREFERENCES[k], np.float32)
    rows = []
    for policy, seed, out in zip(policies, seeds, outs, strict=True):
        key = jax.random.PRNGKey(eval_seed)
        results = evaluate(policy, prefs, episodes, key)
        means = results.returns.mean(1)
        bounds = [ceiling(cfg.env_id, w) for w in prefs]
        fractions = [m / b for m, b in zip(means, bounds, strict=True) if b]
        row = {
            "seed": seed,
            "episodes": episodes,
            "preferences": prefs.tolist(),
            "mean_return": float(means.mean()),
            "fraction_of_ceiling": float(np.mean(fractions)) if fractions else None,
            "returns": [float(m) for m in means],
        }
        optimum = evaluation_optimum(policy, results, key)
        if optimum is not None:
            paired = paired_summary(results, optimum)
            of_optimum = [r["fraction_of_optimum"] for r in paired]
            defined = [f for f in of_optimum if f is not None]
            row.update(
                fractions=of_optimum,
                fraction_se=[r["fraction_of_optimum_se"] for r in paired],
                items=[r["items_mean"] for r in paired],
                items_to_last_gain=[r["items_to_last_gain_mean"] for r in paired],
                mean_fraction=float(np.mean(defined)) if defined else None,
                min_fraction=float(np.min(defined)) if defined else None,
            )
        # written whole or not at all: the file is the task's done-marker
        atomic_write_text(Path(out, EVAL_FILE), json.dumps(row))
        rows.append(row)
    return rows


def sweep(
    env_id: str,
    steps: int,
    grid: dict[str, list],
    seeds: list[int],
    out: str | Path,
    backend,
    episodes: int = 200,
    seeds_per_task: int | None = None,
    base: dict | None = None,
    progress: bool = True,
    preferences: list[list[float]] | None = None,
    preset: str = "thesis",
) -> dict:
    """Run the sweep into ``out`` on ``backend`` (``scale.runner.make_backend``).

    ``base`` overrides config defaults for every point (e.g. ``{"learning_rate": 1e-3}``);
    ``seeds_per_task`` seeds share one task (default: all seeds of a point in one task);
    ``preferences`` ``(P, K)`` where every run is evaluated (default: the selected ones);
    ``preset`` the config every point starts from (``gpbppo.presets``). Returns the summary written to ``sweep.json``.
    """
    env_id = canonical_id(env_id).removesuffix("-v0")
    env, _ = make(env_id)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {seeds}")
    per_task = seeds_per_task or len(seeds)
    if per_task < 1:
        raise ValueError(f"seeds_per_task must be >= 1, got {per_task}")
    out = Path(out)
    names, combos = list(grid), list(itertools.product(*grid.values()))
    tasks, layout = [], []
    for combo in combos:
        values = dict(zip(names, combo, strict=True))
        config = PPOConfig.from_preset(
            preset, env_id=env_id, total_steps=steps, **{**(base or {}), **values}
        )
        config.validate(env.num_objectives)
        point = point_name(values)
        for b in range(0, len(seeds), per_task):
            block = seeds[b : b + per_task]
            outs = [str(out / "runs" / f"{point}-seed{s}") for s in block]
            name = f"{point}/seeds={'+'.join(map(str, block))}"
            tasks.append(
                Task(
                    name,
                    train_and_evaluate,
                    {
                        "config": plain(config),
                        "seeds": block,
                        "outs": outs,
                        "episodes": episodes,
                        "eval_seed": 0,
                        "preferences": preferences,
                        # the training's bar under the tasks' one, in this process only (a
                        # Ray worker's bars would arrive as interleaved log lines)
                        "progress": progress and backend.name == "local",
                    },
                    tuple(Path(o) / EVAL_FILE for o in outs),
                )
            )
            layout += [(name, point, values, s, o) for s, o in zip(block, outs, strict=True)]
    for task in tasks:
        _discard_unreadable(task.outputs)
    report = run_tasks(tasks, backend, progress)
    rows = []
    for name, point, values, seed, run in layout:
        if name in report.failed:
            continue
        result = json.loads(Path(run, EVAL_FILE).read_text())
        rows.append(
            {
                "point": point,
                **values,
                "seed": seed,
                "mean_return": result["mean_return"],
                "fraction_of_ceiling": result["fraction_of_ceiling"],
                **_optimum_columns(result),
                "run": str(Path(run) / "run"),
            }
        )
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        write_csv(out / "sweep.csv", rows)
    summary = {
        "env_id": env_id,
        "steps": steps,
        "grid": grid,
        "seeds": seeds,
        "base": base or {},
        "preset": preset,
        "episodes": episodes,
        "preferences": preferences,
        "backend": backend.name,
        "tasks": [t.name for t in tasks],
        "skipped": report.skipped,
        "failed": {k: v.strip().splitlines()[-1] for k, v in report.failed.items()},
        "points": _point_summary(rows),
    }
    write_json(out / "sweep.json", summary)
    return summary


def _read_eval(path: Path) -> dict | None:
    """A run's ``eval.json``, or None if it is missing or not a whole result."""
    try:
        row = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return row if isinstance(row, dict) and "mean_return" in row else None


def _discard_unreadable(paths) -> None:
    """Delete ``eval.json`` files that are not whole results (an empty one left by a crash
    of an earlier version), so that their task counts as not done and runs again."""
    for path in paths:
        if Path(path).exists() and _read_eval(path) is None:
            warnings.warn(f"{path} is not a complete result; its task runs again", stacklevel=3)
            Path(path).unlink()


def _optimum_columns(result: dict) -> dict:
    """A run's paired-optimum figures as flat columns (``sweep.csv``): ``mean_fraction``,
    ``min_fraction``, and per preference ``fraction@[w]``, ``items@[w]`` (the mean items of
    each objective collected, ``"a/b"``) and, in results since they were recorded,
    ``to_last_gain@[w]`` (those up to the last item of value). Empty off the gathering grids."""
    if "fractions" not in result:
        return {}
    columns = {"mean_fraction": result["mean_fraction"], "min_fraction": result["min_fraction"]}
    to_gain = result.get("items_to_last_gain") or [None] * len(result["preferences"])
    for w, fraction, items, on_the_way in zip(
        result["preferences"], result["fractions"], result["items"], to_gain, strict=True
    ):
        label = format_preference(w)
        columns[f"fraction@{label}"] = fraction
        columns[f"items@{label}"] = "/".join(f"{v:.2f}" for v in items)
        if on_the_way is not None:
            columns[f"to_last_gain@{label}"] = "/".join(f"{v:.2f}" for v in on_the_way)
    return columns


def _point_summary(rows: list[dict]) -> list[dict]:
    """Mean and std over seeds of each point's mean return, fraction of the ceiling and, on
    the gathering grids, of each paired-optimum column (``_optimum_columns``)."""
    points: dict[str, list[dict]] = {}
    for row in rows:
        points.setdefault(row["point"], []).append(row)
    summary = []
    for point, group in points.items():
        returns = np.array([r["mean_return"] for r in group])
        fractions = [
            r["fraction_of_ceiling"] for r in group if r["fraction_of_ceiling"] is not None
        ]
        summary.append(
            {
                "point": point,
                "seeds": len(group),
                "mean_return": float(returns.mean()),
                "std_return": float(returns.std()),
                "fraction_of_ceiling": float(np.mean(fractions)) if fractions else None,
                **_spread(group),
            }
        )
    return summary


def _spread(group: list[dict]) -> dict:
    """``{column: mean, column_std: std}`` over the seeds of each numeric paired-optimum
    column (``mean_fraction``, ``min_fraction``, ``fraction@[w]``) the rows share."""
    columns = [c for c in group[0] if c in ("mean_fraction", "min_fraction") or "fraction@" in c]
    out = {}
    for column in columns:
        values = [r.get(column) for r in group]
        if all(isinstance(v, float) for v in values):
            out[column] = float(np.mean(values))
            out[f"{column}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else None
    return out
