"""``gpbppo reproduce exp1|exp2``: train every model of the study, run the five protocols,
write ``report.md`` and the figures. Every stage checks for its outputs first, so rerunning
with the same ``--out`` resumes where it stopped."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from gpbppo.choices import check_choice
from gpbppo.envs.registry import spec_of
from gpbppo.experiments import protocols
from gpbppo.experiments.report import write_report
from gpbppo.policy import load_policy
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import SAMPLINGS, SELECTED_PREFERENCES, evaluation_grid
from gpbppo.results_io import read_json, write_json
from gpbppo.scale import study
from gpbppo.scale.runner import LocalBackend, Task, run_tasks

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
    # the thesis' Table A.1 budget and docs/spec.md §4 episode counts
    "full": {
        "exp1": Budget(9_000_000, 9_000_000, 3e-4, 100, 1000, 200),
        "exp2": Budget(9_000_000, 9_000_000, 3e-4, 100, 1000, 200),
    },
}


def _front(policy, results: Path, episodes: int, seed: int, backend, blocks: int, progress):
    """The front protocol, its grid evaluated in ``blocks`` tasks when more than one."""
    if blocks == 1:
        return protocols.front(policy, results, episodes, seed, progress=progress)
    grid = evaluation_grid(policy.num_objectives)
    episodes_of_grid = study.evaluate_in_blocks(
        policy.meta["file"], grid, episodes, seed, blocks, results / "front-blocks", backend
    )
    return protocols.front(policy, results, episodes, seed, results=episodes_of_grid)


def reproduce(
    experiment: str,
    out: str | Path,
    budget: str | Budget = "small",
    seed: int = 0,
    progress: bool = True,
    log=print,
    backend=None,
    eval_blocks: int = 1,
) -> Path:
    """Run the whole study into ``out``; returns the path of ``report.md``.

    ``budget`` is "small", "full" or a ``Budget`` of your own. ``backend``
    (``scale.runner.make_backend``; default: in process) runs the training tasks, and the
    front's 0.01-grid evaluation in ``eval_blocks`` blocks of preferences; the results files
    are the same whatever the backend and the number of blocks.
    """
    if eval_blocks < 1:
        raise ValueError(f"eval_blocks must be >= 1, got {eval_blocks}")
    check_choice(experiment, EXPERIMENTS, "experiment")
    if isinstance(budget, Budget):
        b, budget = budget, "custom"
    else:
        b = BUDGETS[check_choice(budget, BUDGETS, "budget")][experiment]
    env_id = EXPERIMENTS[experiment]
    out = Path(out)
    models, results = out / "models", out / "results"
    results.mkdir(parents=True, exist_ok=True)
    timings_file = results / "timings.json"
    timings = read_json(timings_file).get("timings", {}) if timings_file.exists() else {}

    # ---------------------------------------------------------------- training
    # one task per GPB model and one for the vmapped standard-PPO runs: on Ray they train
    # side by side; a finished model is never retrained
    backend = backend or LocalBackend()
    local = backend.name == "local"
    start = time.perf_counter()
    tasks, gpb_dirs = [], {}
    for sampling in SAMPLINGS:
        config = PPOConfig(
            env_id=env_id, total_steps=b.gpb_steps, sampling=sampling, learning_rate=b.learning_rate
        )
        run = gpb_dirs[sampling] = models / f"gpb-{sampling}"
        tasks.append(
            Task(
                f"train GPB PPO (sampling {sampling})",
                study.train_task,
                {
                    "config": study.plain(config),
                    "seed": seed,
                    "out": str(run),
                    "progress": progress and local,
                },
                (study.final_checkpoint(run, config),),
            )
        )
    k = spec_of(env_id).num_objectives
    prefs = SELECTED_PREFERENCES[k]
    ppo_config = PPOConfig(
        env_id=env_id, total_steps=b.ppo_steps, learning_rate=b.learning_rate, preference=prefs[0]
    )
    ppo_dirs = [models / ("ppo-" + "-".join(f"{v:g}" for v in p)) for p in prefs]
    tasks.append(
        Task(
            f"train standard PPO at {len(prefs)} preferences",
            study.train_many_task,
            {
                "config": study.plain(ppo_config),
                "preferences": [list(p) for p in prefs],
                "seed": seed,
                "outs": [str(d) for d in ppo_dirs],
                "progress": progress and local,
            },
            tuple(study.final_checkpoint(d, ppo_config) for d in ppo_dirs),
        )
    )
    for task in tasks:
        if not task.done():
            log(f"{task.name} ({backend.name})")
    report = run_tasks(tasks, backend, progress=progress and not local)
    report.raise_if_failed()
    if len(report.skipped) < len(tasks):  # a rerun that only reloads keeps the first timing
        timings["training_s"] = time.perf_counter() - start
    write_json(timings_file, {"timings": timings})
    gpb = {sampling: load_policy(run) for sampling, run in gpb_dirs.items()}
    baselines = dict(zip(prefs, [load_policy(d) for d in ppo_dirs], strict=True))

    # -------------------------------------------------------------- protocols
    stages = [
        (
            "front",
            lambda: _front(
                gpb["float"], results, b.front_episodes, seed, backend, eval_blocks, progress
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
