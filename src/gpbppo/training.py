"""Host-side training loop: jitted chunks of updates with a progress bar, a metrics file
(JSONL, one line per update) and checkpoints between chunks, in a run directory (its files:
``gpbppo.run_dir``).

A run directory holds one run: a second trainer is refused while the first holds the lock,
a new run of another config or seed is refused where one exists (``force`` replaces it), a
resume whose checkpoint disagrees with ``run.json`` is refused, and every file is written
atomically (``gpbppo.files``), so a kill leaves the newest complete checkpoint to resume from.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from gpbppo import compilation_cache
from gpbppo.checkpoint import (
    CHECKPOINT_DIR,
    MAX_CHECKPOINT_BYTES,
    CheckpointError,
    check_named,
    read_latest_checkpoint,
    require_finite,
    unflatten_named,
)
from gpbppo.files import atomic_write_bytes, clean_stale_temporaries, run_lock
from gpbppo.policy import Policy, config_from_header, load_policy, policy_from_params
from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.factory import make_trainer
from gpbppo.ppo.state import LATER_FIELDS, RunnerState, later_field_defaults
from gpbppo.ppo.train import PPO
from gpbppo.run_dir import (
    METRICS_FILE,
    RUN_FILE,
    RunDirError,
    claim_run_dir,
    header_seed,
    load_run_config,
    read_run_file,
    recorded_keep_every,
    run_meta,
    run_path,
    same_config,
    same_run,
    save_run_checkpoint,
    truncate_metrics,
    write_run_file,
)

# An in-training evaluation: ``evaluate(policy, seed) -> {"eval/...": value}``, called with
# the policy of the current parameters and the run's seed plus the updates done (so that each
# evaluation draws other episodes, and a resumed run repeats the uninterrupted run's). The
# evaluation layer provides them (``evaluation.mo.training_evaluation``): passed in, not
# imported, so the training loop depends on no evaluation code.
Evaluation = Callable[[Policy, int], dict]


def chunk_length(num_updates: int, target: int) -> int:
    """The largest divisor of ``num_updates`` not above ``target`` (one compile per run),
    unless that is tiny, then ``target`` (a second compile for the remainder)."""
    target = max(1, min(target, num_updates))
    for size in range(target, 0, -1):
        if num_updates % size == 0:
            return size if size >= target // 2 else target
    return target


def _metric_rows(metrics: dict, first_update: int, batch_size: int) -> list[dict]:
    host = jax.device_get(metrics)
    count = len(next(iter(host.values())))
    rows = []
    for i in range(count):
        update = first_update + i + 1
        row = {"update": update, "step": update * batch_size}
        for name, values in host.items():
            value = np.asarray(values[i])
            row[name] = value.tolist() if value.ndim else float(value)
        rows.append(row)
    return rows


class TrainingDiverged(RuntimeError):
    """A loss or parameter became NaN or infinite; the last good checkpoint is kept."""


def _check_finite(runner: RunnerState, rows: list[dict]) -> None:
    for row in rows:
        bad = [
            name
            for name, value in row.items()
            if name.startswith("losses/") and not np.isfinite(value)
        ]
        if bad:
            raise TrainingDiverged(
                f"non-finite {', '.join(bad)} at update {row['update']} (step {row['step']}); "
                "training stopped, the last good checkpoint is kept"
            )
    leaves = jax.tree.leaves(runner.params)
    if not all(bool(np.isfinite(np.asarray(leaf)).all()) for leaf in leaves):
        raise TrainingDiverged(
            f"non-finite parameters after update {rows[-1]['update']}; training stopped, the "
            "last good checkpoint is kept"
        )


def _restore(run_dir: Path, ppo: PPO) -> tuple[RunnerState, int]:
    """The runner state of the newest good checkpoint of ``run_dir`` and its seed; refused
    if its config or environment is not the one ``run.json`` records.

    Bounded: the state's arrays are checked against the trainer's abstract state
    (``jax.eval_shape``: nothing allocated) before any is read, and only they are read; the
    parameters and optimiser state must be finite. A fresh state is built only for an older
    checkpoint that lacks a field added since (``LATER_FIELDS``)."""
    abstract = jax.eval_shape(ppo.init, jax.random.PRNGKey(0))
    nbytes = sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(abstract))
    if nbytes > MAX_CHECKPOINT_BYTES:
        raise CheckpointError(
            f"{run_dir}: its config asks for a training state of {nbytes / 2**30:.1f} GiB, over "
            f"the {MAX_CHECKPOINT_BYTES / 2**30:.0f} GiB a checkpoint may hold"
        )

    def restore(file: Path, meta: dict, arrays) -> tuple[dict, RunnerState]:
        config_from_header(file, meta)
        header_seed(file, meta)
        missing = {f"state/{name}": None for name in LATER_FIELDS if f"state/{name}" not in arrays}
        check_named(abstract, arrays, "state", missing)  # shapes and sizes, before reading
        defaults = later_field_defaults(ppo.init(jax.random.PRNGKey(0)), {}) if missing else {}
        runner = unflatten_named(abstract, arrays, "state", defaults)
        require_finite((runner.params, runner.opt_state), file)
        return meta, runner

    file, (meta, runner) = read_latest_checkpoint(run_dir, restore)
    recorded = read_run_file(run_dir)
    if recorded is not None and not same_config(recorded, meta):
        raise RunDirError(
            f"{file} is not a checkpoint of the run in {run_dir / RUN_FILE} (its config or "
            f"environment differ: {meta.get('env_id')} against {recorded.get('env_id')}); "
            "refusing to resume a mixed run directory"
        )
    return jax.tree.map(jnp.asarray, runner), meta["seed"]


def train(
    config: PPOConfig | None,
    seed: int = 0,
    out: str | Path | None = None,
    chunk_updates: int = 50,
    checkpoint_every: int = 1,
    keep: int = 3,
    progress: bool = True,
    resume: bool = False,
    trackers: list | None = None,
    eval_every: int = 0,
    evaluate: Evaluation | None = None,
    force: bool = False,
    keep_every: int | None = None,
) -> Policy:
    """Train one run of GPB PPO (or standard PPO if ``config.preference`` is set).

    With ``out``, writes ``run.json``, ``metrics.jsonl`` and checkpoints every
    ``checkpoint_every`` chunks (and at the end), holding ``out``'s ``run_lock`` throughout
    (``files.RunLocked`` if another process trains it). A new run is refused where ``out``
    holds another one (``claim_run_dir``; ``force`` replaces it). With ``resume``, continues
    from the newest good checkpoint in ``out`` (its config and seed win; ``config`` may be
    None) and ends exactly where an uninterrupted run would. ``trackers`` (``tracking.make_trackers``) receive every
    metrics row. Every ``eval_every`` updates (chunks are made no longer; 0: never) and at the
    end, ``evaluate`` (an ``Evaluation``, e.g. ``evaluation.mo.training_evaluation(32, 5)``: the
    ``eval/hypervolume`` and ``eval/eum`` at equally spaced preferences) adds its metrics to
    that update's row. The environment is built once, by the trainer, and the config validated
    against it. ``keep_every`` (steps; 0: none): besides the ``keep`` newest checkpoints, keep
    the first at or past every multiple of it, step 0 included, the points of a learning curve
    (``experiments.curve``); recorded in ``run.json``, so None on ``resume`` keeps the run's
    own (0 for a new run). Returns the trained ``Policy``.
    """
    compilation_cache.enable()  # before the first compile (GPBPPO_COMPILATION_CACHE=0: off)
    if eval_every < 0 or (eval_every and evaluate is None):
        raise ValueError(f"eval_every={eval_every} needs an evaluate function (and must be >= 0)")
    if not eval_every:
        evaluate = None  # eval_every 0: never
    run_dir = run_path(out) if out is not None else None
    if resume and run_dir is None:
        raise ValueError("resume needs the run directory (out)")
    if not resume and config is None:
        raise ValueError("a new run needs a config")
    if resume and not run_dir.exists():
        raise CheckpointError(f"no run directory or checkpoint at {run_dir}")
    if keep_every is not None and (isinstance(keep_every, bool) or keep_every < 0):
        raise ValueError(f"keep_every must be a number of steps >= 0, got {keep_every}")
    if keep_every and run_dir is None:
        raise ValueError("keep_every keeps checkpoints: it needs the run directory (out)")
    lock = run_lock(run_dir) if run_dir is not None else contextlib.nullcontext()
    with lock:
        if run_dir is not None:
            for folder in (run_dir, run_dir / CHECKPOINT_DIR):
                clean_stale_temporaries(folder)  # a killed writer's; we are the only writer
        if resume:
            config = load_run_config(run_dir)
            if keep_every is None:
                keep_every = recorded_keep_every(run_dir)
        elif run_dir is not None:
            claim_run_dir(run_dir, config, seed, force)
        return _train(
            config,
            seed,
            run_dir,
            chunk_updates,
            checkpoint_every,
            keep,
            keep_every or 0,
            progress,
            resume,
            trackers,
            eval_every,
            evaluate,
        )


def _train(
    config: PPOConfig,
    seed: int,
    run_dir: Path | None,
    chunk_updates: int,
    checkpoint_every: int,
    keep: int,
    keep_every: int,
    progress: bool,
    resume: bool,
    trackers: list | None,
    eval_every: int,
    evaluate: Evaluation | None,
) -> Policy:
    """``train``'s loop, in a run directory already locked and claimed (or none)."""
    ppo = make_trainer(config)
    if resume:
        runner, seed = _restore(run_dir, ppo)
        truncate_metrics(run_dir / METRICS_FILE, int(runner.update))
    else:
        runner = ppo.init(jax.random.PRNGKey(seed))
        if run_dir is not None:
            write_run_file(run_dir, config, seed, 0, keep_every)
            atomic_write_bytes(run_dir / METRICS_FILE, b"")
            # resumable from the start, and a learning curve's first point
            save_run_checkpoint(run_dir, config, seed, runner, keep, keep_every)
    total = config.num_updates
    # evaluations fall on chunk ends: chunks no longer than the evaluation period
    chunk = chunk_length(total, min(chunk_updates, eval_every or chunk_updates))
    recent: deque[float] = deque(maxlen=20)
    done_updates = first_update = int(runner.update)
    chunks, start = 0, time.perf_counter()
    try:
        with tqdm(
            total=total * config.batch_size,
            initial=done_updates * config.batch_size,
            unit="step",
            unit_scale=True,
            disable=not progress,
            desc="train",
            dynamic_ncols=True,
        ) as bar:
            while done_updates < total:
                # chunk boundaries are multiples of `chunk` from update 0, so a resumed run
                # compiles and runs exactly the same programs as an uninterrupted one
                n = min(chunk - done_updates % chunk, total - done_updates)
                runner, metrics = ppo.run(runner, n)
                rows = _metric_rows(metrics, done_updates, config.batch_size)
                _check_finite(runner, rows)
                done_updates += n
                chunks += 1
                elapsed = time.perf_counter() - start
                for row in rows:
                    row["charts/SPS"] = (done_updates - first_update) * config.batch_size / elapsed
                    recent.append(row["charts/episodic_return"])
                if evaluate is not None and (
                    done_updates // eval_every > (done_updates - n) // eval_every
                    or done_updates == total
                ):
                    policy = _policy(ppo, runner.params)
                    rows[-1].update(evaluate(policy, seed + int(runner.update)))
                for tracker in trackers or ():
                    for row in rows:
                        tracker.log(row, row["step"])
                if run_dir is not None:
                    with open(run_dir / METRICS_FILE, "a") as handle:
                        handle.writelines(json.dumps(row) + "\n" for row in rows)
                    if chunks % checkpoint_every == 0 or done_updates == total:
                        save_run_checkpoint(run_dir, config, seed, runner, keep, keep_every)
                        # run.json's step follows the newest checkpoint
                        write_run_file(run_dir, config, seed, done_updates, keep_every)
                bar.update(n * config.batch_size)
                bar.set_postfix(
                    ret=f"{np.mean(recent):.2f}", sps=f"{rows[-1]['charts/SPS']:.0f}", refresh=False
                )
    finally:
        ppo.close()  # the host path's environments
    return _policy(ppo, runner.params, run_meta(config, seed, done_updates))


def _policy(ppo: PPO, params: dict, meta: dict | None = None) -> Policy:
    """The policy of ``params`` on the trainer's own environment (not built again)."""
    return policy_from_params(ppo.config, params, meta, env=ppo.env, env_params=ppo.env_params)


def train_many(
    config: PPOConfig,
    preferences: list[tuple[float, ...]],
    seed: int,
    outs: list[str | Path],
    chunk_updates: int = 50,
    keep: int = 2,
    progress: bool = True,
) -> list[Policy]:
    """Standard PPO at several fixed preferences as one vmapped program (one compile).

    Run ``i`` trains at ``preferences[i]`` from key ``fold_in(PRNGKey(seed), i)`` and writes
    its own run directory ``outs[i]`` (checkpoints of its slice of the stacked state). A rerun
    skips runs that are already finished and resumes a stack killed part-way from its runs'
    checkpoints (``_resume_stacked``).
    """
    if len(preferences) != len(outs):
        raise ValueError(f"{len(preferences)} preferences but {len(outs)} run directories")
    base = jax.random.PRNGKey(seed)
    keys = [jax.random.fold_in(base, i) for i in range(len(preferences))]
    configs = [config.replace(preference=tuple(float(v) for v in p)) for p in preferences]
    return _train_stacked(configs, keys, [seed] * len(outs), outs, chunk_updates, keep, progress)


def train_seeds(
    config: PPOConfig,
    seeds: list[int],
    outs: list[str | Path],
    chunk_updates: int = 50,
    keep: int = 2,
    progress: bool = True,
) -> list[Policy]:
    """One config (GPB PPO, or standard PPO if ``config.preference`` is set) at several seeds
    as one vmapped program: run ``i`` starts from ``PRNGKey(seeds[i])`` and writes ``outs[i]``.
    A rerun skips runs that are already finished and resumes a stack killed part-way from its
    runs' checkpoints (``_resume_stacked``)."""
    if len(seeds) != len(outs):
        raise ValueError(f"{len(seeds)} seeds but {len(outs)} run directories")
    keys = [jax.random.PRNGKey(s) for s in seeds]
    return _train_stacked(
        [config] * len(seeds), keys, list(seeds), outs, chunk_updates, keep, progress
    )


def _train_stacked(
    configs: list[PPOConfig],
    keys: list[jax.Array],
    seeds: list[int],
    outs: list[str | Path],
    chunk_updates: int,
    keep: int,
    progress: bool,
) -> list[Policy]:
    """Runs that differ only in key and fixed preference, stacked and trained together."""
    compilation_cache.enable()  # before the first compile (GPBPPO_COMPILATION_CACHE=0: off)
    with contextlib.ExitStack() as locks:
        for out in outs:  # each run directory held for the whole program, as `train` holds it
            locks.enter_context(run_lock(run_path(out)))
        return _train_stacked_locked(configs, keys, seeds, outs, chunk_updates, keep, progress)


def _resume_stacked(
    ppo: PPO,
    configs: list[PPOConfig],
    keys: list[jax.Array],
    seeds: list[int],
    outs: list[str | Path],
    metas: list[dict | None],
) -> tuple[RunnerState, int]:
    """The stacked runners to train and the update they are at: each run's newest checkpoint
    when every run of the stack has one of its own config and seed at the same update (a
    stack killed part-way, e.g. a sweep task at the end of a session), else fresh runners
    from ``keys`` at update 0. Metric lines newer than the checkpoints are dropped."""
    updates = {meta.get("update") for meta in metas if meta is not None}
    resumable = (
        all(meta is not None for meta in metas)
        and len(updates) == 1
        and all(same_run(m, c, s) for m, c, s in zip(metas, configs, seeds, strict=True))
    )
    if not resumable:
        return ppo.init_many(keys, [c.preference for c in configs]), 0
    runners = [_restore(Path(out), ppo)[0] for out in outs]
    update = int(runners[0].update)
    for out in outs:
        truncate_metrics(Path(out) / METRICS_FILE, update)
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *runners), update


def _train_stacked_locked(
    configs: list[PPOConfig],
    keys: list[jax.Array],
    seeds: list[int],
    outs: list[str | Path],
    chunk_updates: int,
    keep: int,
    progress: bool,
) -> list[Policy]:
    """``_train_stacked`` in run directories already locked."""
    ppo = make_trainer(configs[0])
    total = ppo.config.num_updates
    metas = []
    for out in outs:
        try:  # the header alone says whether the run finished
            metas.append(read_latest_checkpoint(Path(out), lambda file, meta, arrays: meta)[1])
        except ValueError:
            metas.append(None)
    if not all(meta is not None and meta.get("update") == total for meta in metas):
        runners, done = _resume_stacked(ppo, configs, keys, seeds, outs, metas)
        chunk = chunk_length(total, chunk_updates)
        with tqdm(
            total=total * ppo.config.batch_size * len(outs),
            initial=done * ppo.config.batch_size * len(outs),
            unit="step",
            unit_scale=True,
            disable=not progress,
            desc="train" if len(outs) == 1 else f"train {len(outs)} runs",
            dynamic_ncols=True,
        ) as bar:
            while done < total:
                # chunk ends at multiples of `chunk` from update 0, as in `_train`: a resumed
                # stack runs the same programs as an uninterrupted one
                n = min(chunk - done % chunk, total - done)
                runners, metrics = ppo.run_many(runners, n)
                for i, out in enumerate(outs):
                    run_dir = Path(out)
                    run_dir.mkdir(parents=True, exist_ok=True)
                    runner = jax.tree.map(lambda x, i=i: x[i], runners)
                    rows = _metric_rows(
                        jax.tree.map(lambda x, i=i: x[i], metrics), done, ppo.config.batch_size
                    )
                    _check_finite(runner, rows)
                    mode = "a" if done else "w"
                    with open(run_dir / METRICS_FILE, mode) as handle:
                        handle.writelines(json.dumps(row) + "\n" for row in rows)
                    save_run_checkpoint(run_dir, configs[i], seeds[i], runner, keep)
                    # as `_train`'s: a run of a stack is a run directory like any other, which
                    # `train --resume` continues and run.json describes
                    write_run_file(run_dir, configs[i], seeds[i], done + n)
                done += n
                bar.update(n * ppo.config.batch_size * len(outs))
    return [load_policy(out) for out in outs]
