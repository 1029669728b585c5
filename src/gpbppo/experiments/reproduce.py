"""``gpbppo reproduce exp1|exp2``: train every model of the study, run the five protocols,
write ``report.md`` and the figures. Every stage checks for its outputs first, so rerunning
with the same ``--out`` resumes where it stopped."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from gpbppo.checkpoint import latest_checkpoint, read_checkpoint
from gpbppo.experiments import protocols
from gpbppo.experiments.report import write_report
from gpbppo.experiments.results import read_json, write_json
from gpbppo.policy import load_policy
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import SAMPLINGS, SELECTED_PREFERENCES
from gpbppo.training import train, train_many

EXPERIMENTS = {"exp1": "gather-2obj", "exp2": "gather-3obj"}


@dataclass(frozen=True)
class Budget:
    """Training steps and evaluation episodes of one reproduction."""

    gpb_steps: int
    ppo_steps: int
    learning_rate: float
    front_episodes: int
    compare_episodes: int
    shift_episodes: int


BUDGETS = {
    # a smoke-scale study: minutes on 2 CPU cores (exp1 about 15), far below the thesis
    "small": {
        "exp1": Budget(250_000, 60_000, 1e-3, 50, 1000, 100),
        "exp2": Budget(250_000, 60_000, 1e-3, 5, 500, 50),
    },
    # the thesis' Table A.1 budget and SPEC §4 episode counts
    "full": {
        "exp1": Budget(9_000_000, 9_000_000, 3e-4, 100, 1000, 200),
        "exp2": Budget(9_000_000, 9_000_000, 3e-4, 100, 1000, 200),
    },
}


def _finished(run_dir: Path, total_updates: int) -> bool:
    try:
        meta, _ = read_checkpoint(latest_checkpoint(run_dir))
    except ValueError:
        return False
    return meta["update"] == total_updates


def reproduce(
    experiment: str,
    out: str | Path,
    budget: str | Budget = "small",
    seed: int = 0,
    progress: bool = True,
    log=print,
) -> Path:
    """Run the whole study into ``out``; returns the path of ``report.md``.

    ``budget`` is "small", "full" or a ``Budget`` of your own.
    """
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {', '.join(EXPERIMENTS)}, got {experiment!r}")
    if isinstance(budget, Budget):
        b, budget = budget, "custom"
    elif budget in BUDGETS:
        b = BUDGETS[budget][experiment]
    else:
        raise ValueError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    env_id = EXPERIMENTS[experiment]
    out = Path(out)
    models, results = out / "models", out / "results"
    results.mkdir(parents=True, exist_ok=True)
    timings_file = results / "timings.json"
    timings = read_json(timings_file).get("timings", {}) if timings_file.exists() else {}

    # ---------------------------------------------------------------- training
    start = time.perf_counter()
    trained = False
    gpb = {}
    for sampling in SAMPLINGS:
        config = PPOConfig(
            env_id=env_id, total_steps=b.gpb_steps, sampling=sampling, learning_rate=b.learning_rate
        )
        run = models / f"gpb-{sampling}"
        if not _finished(run, config.num_updates):
            trained = True
            log(f"training GPB PPO (sampling {sampling}) -> {run}")
            resume = run.exists() and any(run.glob("checkpoints/step_*.npz"))
            train(config, seed=seed, out=run, progress=progress, resume=resume)
        gpb[sampling] = load_policy(run)
    k = gpb["float"].num_objectives
    prefs = SELECTED_PREFERENCES[k]
    ppo_config = PPOConfig(
        env_id=env_id, total_steps=b.ppo_steps, learning_rate=b.learning_rate, preference=prefs[0]
    )
    ppo_dirs = [models / ("ppo-" + "-".join(f"{v:g}" for v in p)) for p in prefs]
    if not all(_finished(d, ppo_config.num_updates) for d in ppo_dirs):
        trained = True
        log(f"training standard PPO at {len(prefs)} preferences (one vmapped program)")
    ppo_policies = train_many(ppo_config, list(prefs), seed, ppo_dirs, progress=progress)
    baselines = dict(zip(prefs, ppo_policies, strict=True))
    if trained:  # a rerun that only reloads models keeps the time of the run that trained
        timings["training_s"] = time.perf_counter() - start
    write_json(timings_file, {"timings": timings})

    # -------------------------------------------------------------- protocols
    stages = [
        (
            "front",
            lambda: protocols.front(
                gpb["float"], results, b.front_episodes, seed, progress=progress
            ),
        ),
        (
            "compare",
            lambda: protocols.compare(gpb["float"], baselines, results, b.compare_episodes, seed),
        ),
        (
            "granularity",
            lambda: protocols.granularity(gpb, results, b.front_episodes, seed, progress=progress),
        ),
        (
            "time_shift",
            lambda: protocols.time_shift(gpb["float"], baselines, results, b.shift_episodes, seed),
        ),
        (
            "region_shift",
            lambda: protocols.region_shift(
                gpb["float"], results, episodes=b.shift_episodes, seed=seed
            ),
        ),
    ]
    for name, stage in stages:
        if (results / f"{name}.json").exists():
            log(f"{name}: results found, skipped")
            continue
        log(f"evaluating: {name}")
        t = time.perf_counter()
        stage()
        timings[f"{name}_s"] = time.perf_counter() - t
        write_json(timings_file, {"timings": timings})
    notes = [
        f"budget `{budget}`: GPB PPO {b.gpb_steps:,} steps per granularity model, standard PPO "
        f"{b.ppo_steps:,} steps per preference, learning rate {b.learning_rate:g} (the thesis: "
        "9e6 steps at 3e-4)",
        "wall-clock: " + ", ".join(f"{k.removesuffix('_s')} {v:.0f}s" for k, v in timings.items()),
    ]
    title = f"Reproduction of the thesis' {experiment} ({env_id})"
    return write_report(out, title, env_id, notes)
