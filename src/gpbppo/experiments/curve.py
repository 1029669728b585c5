"""A learning curve in the quality measure: the paired fraction of the exact optimum reached
at each checkpoint a run kept (``gpbppo train --keep-every STEPS``), ``gpbppo eval curve``.

The training return that ``metrics.jsonl`` logs mixes the layouts' luck with the policy's
quality and is measured under the training preferences; this curve plays the same episodes
(the same layouts, the same keys) with every checkpoint at chosen preferences and pairs each
with the optimum of its layout (``evaluation.paired``). So two points of the curve differ by
the policy only, and the optimum, which depends on the layouts alone, is computed once.

Writes ``<out>/curve.csv`` (one row per checkpoint and preference: ``step``, then
``evaluate``'s summary and ``paired_summary``'s columns), ``<out>/curve.json`` (the run, the
checkpoints, the episodes and seed, and per step the mean and worst fraction over the
preferences) and ``<out>/curve.png`` (``plots.plot_curve``).

A curve grows with its run: called again with the same ``out`` on the same run (its config and
seed) and the same settings, it evaluates only the checkpoints the curve lacks and keeps the
points of those the run has since rotated out (``train --keep`` keeps the newest few). It may
run while the run trains: the files are written after every checkpoint (so an interrupted curve
resumes where it stopped), and a checkpoint rotated out before it was read is left out with a
warning. Any other curve already in ``out`` is refused, never overwritten.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import jax
import numpy as np
from tqdm.auto import tqdm

from gpbppo.checkpoint import CheckpointError, checkpoint_step, list_checkpoints
from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
from gpbppo.evaluation.rollout import evaluate
from gpbppo.policy import Policy, load_policy
from gpbppo.preferences import SELECTED_PREFERENCES
from gpbppo.results_io import nest_lists, read_csv, read_json, write_csv, write_json


def learning_curve(
    run_dir: str | Path,
    out: str | Path,
    preferences=None,
    episodes: int = 1000,
    seed: int = 0,
    greedy: bool = False,
    progress: bool = False,
    symmetry: str | None = None,
    rollout_improvement: bool = False,
) -> list[dict]:
    """Evaluate every checkpoint of ``run_dir`` (oldest first) on the same episodes, but for
    those a curve of the same run and settings already in ``out`` holds (module docstring).

    Args:
        run_dir: a run directory of a gathering grid (the optimum is defined there only).
        out: the results directory.
        preferences: ``(P, K)``; default the environment's selected preferences (the
            thesis' 10 for two objectives, 15 for three).
        episodes: episodes per preference and checkpoint (``evaluate``'s keys from ``seed``:
            the same layouts at every checkpoint, those ``gpbppo evaluate --seed`` plays).
        greedy: take the most likely action instead of sampling.
        progress: a bar over the checkpoints.
        symmetry: evaluate each checkpoint averaged over the grid's symmetries
            (``Policy.with_symmetry``); None: the run's own network.
        rollout_improvement: play each checkpoint's greedy policy improved by one step of
            rollout (``evaluation.planning``; about ``A T`` times the compute of greedy play).

    Returns the rows of ``curve.csv``: per checkpoint and preference ``step``, ``checkpoint``,
    ``evaluate``'s ``summary`` (``preference``, ``return_mean``, ...) and ``paired_summary``
    (``optimum_mean``, ``fraction_of_optimum`` ± ``_se``, ``items_mean``, ...).
    """
    run_dir, out = Path(run_dir), Path(out)
    if not run_dir.is_dir():
        raise CheckpointError(
            f"{run_dir} is not a run directory (a learning curve needs its checkpoints)"
        )
    files = list_checkpoints(run_dir)
    if not files:
        raise CheckpointError(f"{run_dir} holds no checkpoint (expected checkpoints/step_*.npz)")
    key = jax.random.PRNGKey(seed)
    command = "a learning curve (gpbppo eval curve)"
    first = load_policy(files[0]).require_gathering(command).with_symmetry(symmetry)
    env_id, prefs = first.env_id, _preferences(first, preferences)
    settings = {
        "run_fingerprint": run_fingerprint(run_dir),
        "env_id": env_id,
        "episodes": episodes,
        "seed": seed,
        "greedy": greedy,
        "rollout_improvement": rollout_improvement,
        "symmetry": first.config.symmetry,
        "preferences": prefs.tolist(),
    }
    earlier = _earlier_rows(out, settings)
    evaluated = {row["step"] for row in earlier}
    todo = [file for file in files if checkpoint_step(file) not in evaluated]
    optimum, rows, rotated = None, list(earlier), []
    for file in tqdm(todo, desc="curve", unit="checkpoint", disable=not progress):
        try:
            policy = load_policy(file).require_gathering(command).with_symmetry(symmetry)
        except CheckpointError:
            if file.exists():
                raise
            # the run, still training, rotated it out (``train --keep`` keeps the newest few;
            # the milestones stay): what is gone is not part of the curve
            rotated.append(file.name)
            continue
        if policy.env_id != env_id:
            raise CheckpointError(f"{file} is of {policy.env_id}, the run's first of {env_id}")
        results = evaluate(
            policy, prefs, episodes, key, greedy=greedy, rollout_improvement=rollout_improvement
        )
        if optimum is None:  # the layouts', the same for every checkpoint
            optimum = evaluation_optimum(policy, results, key)
        step = checkpoint_step(file)
        for summary, paired in zip(
            results.summary(), paired_summary(results, optimum), strict=True
        ):
            paired.pop("preference", None)
            rows.append({"step": step, "checkpoint": file.name, **summary, **paired})
        rows.sort(key=lambda row: row["step"])  # stable: preferences in order
        # after every checkpoint: an interrupted curve keeps what it evaluated, and resumes
        _write_curve(out, run_dir, settings, rows)
    if rotated:
        warnings.warn(
            f"{len(rotated)} checkpoint(s) rotated out by the run while the curve was "
            f"evaluated, not in it: {', '.join(rotated)}",
            stacklevel=2,
        )
    if not rows:
        raise CheckpointError(f"every checkpoint of {run_dir} was rotated out while it was read")
    _write_curve(out, run_dir, settings, rows)
    from gpbppo.plots import plot_curve

    plot_curve(out / "curve.csv", out)
    return rows


def _write_curve(out: Path, run_dir: Path, settings: dict, rows: list[dict]) -> None:
    """``curve.csv`` and ``curve.json`` (each written atomically) for ``rows``."""
    write_csv(out / "curve.csv", rows)
    write_json(
        out / "curve.json",
        {
            "protocol": "curve",
            "run": str(run_dir),
            **settings,
            "checkpoints": sorted({row["checkpoint"] for row in rows}),
            "optimum": "the exact optimum of the episodes played, the same layouts at every "
            "checkpoint (docs/spec.md §5.3); fraction_of_optimum: mean return / mean optimum "
            "over them, standard error by the delta method",
            "by_step": curve_summary(rows),
        },
    )


def run_fingerprint(run_dir: Path) -> str:
    """A short hash of what makes a run's checkpoints what they are: its config and seed
    (``run.json``), the same however far the run has trained (training is reproducible from
    the seed, so a run trained again from them has the same checkpoints)."""
    meta = read_json(Path(run_dir) / "run.json")
    identity = {name: meta.get(name) for name in ("config", "seed", "env_id")}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


# settings a curve.json may lack (written before they existed), at the value it was made with
SETTING_DEFAULTS = {"symmetry": "none", "rollout_improvement": False}


def _earlier_rows(out: Path, settings: dict) -> list[dict]:
    """The rows of a curve already in ``out`` of the same run and settings (none if ``out``
    holds no curve); any other curve there is refused."""
    if not (out / "curve.json").is_file():
        return []
    earlier = read_json(out / "curve.json")
    # a curve of before a setting existed was made at its default
    differ = [
        name
        for name, value in settings.items()
        if earlier.get(name, SETTING_DEFAULTS.get(name)) != value
    ]
    if differ or not (out / "curve.csv").is_file():
        raise ValueError(
            f"{out} holds a learning curve of another run or other settings "
            f"({', '.join(differ) or 'no curve.csv'} differ): give another --out"
        )
    rows = [nest_lists(row) for row in read_csv(out / "curve.csv")]
    for row in rows:  # read_csv reads every number as a float
        row["step"], row["episodes"] = int(row["step"]), int(row["episodes"])
    return rows


def _preferences(policy: Policy, preferences) -> np.ndarray:
    if preferences is None:
        if policy.num_objectives not in SELECTED_PREFERENCES:
            raise ValueError("give the preferences: the environment has no selected ones")
        preferences = SELECTED_PREFERENCES[policy.num_objectives]
    return np.atleast_2d(np.asarray(preferences, np.float32))


def curve_summary(rows: list[dict]) -> list[dict]:
    """Per step (ascending): ``mean_fraction`` and ``worst_fraction`` of the optimum over the
    preferences, and ``worst_preference``; None where no fraction is defined."""
    steps: dict[int, list[dict]] = {}
    for row in rows:
        steps.setdefault(int(row["step"]), []).append(row)
    summary = []
    for step in sorted(steps):
        defined = [r for r in steps[step] if r.get("fraction_of_optimum") is not None]
        fractions = [r["fraction_of_optimum"] for r in defined]
        worst = defined[int(np.argmin(fractions))] if defined else None
        summary.append(
            {
                "step": step,
                "mean_fraction": float(np.mean(fractions)) if fractions else None,
                "worst_fraction": None if worst is None else worst["fraction_of_optimum"],
                "worst_preference": None if worst is None else worst["preference"],
            }
        )
    return summary


__all__ = ["curve_summary", "learning_curve", "run_fingerprint"]
