"""Host-side training loop: jitted chunks of updates with a progress bar, a metrics file
(JSONL, one line per update) and checkpoints between chunks, in a run directory::

    runs/NAME/
      run.json              config, seed, env id, package version
      metrics.jsonl         {"update", "step", "charts/episodic_return", "losses/...", ...}
      checkpoints/step_*.npz  the full RunnerState (newest ``keep`` kept)
"""

from __future__ import annotations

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
from gpbppo._version import __version__
from gpbppo.checkpoint import (
    checkpoint_name,
    latest_checkpoint,
    prune_checkpoints,
    read_checkpoint,
    save_checkpoint,
    unflatten_named,
)
from gpbppo.files import atomic_write_bytes
from gpbppo.policy import Policy, load_policy, policy_from_params
from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.factory import make_trainer
from gpbppo.ppo.train import PPO, RunnerState

RUN_FILE = "run.json"
METRICS_FILE = "metrics.jsonl"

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


def run_meta(config: PPOConfig, seed: int, update: int) -> dict:
    return {
        "config": config.to_dict(),
        "env_id": config.env_id,
        "seed": seed,
        "update": update,
        "step": update * config.batch_size,
        "gpbppo_version": __version__,
    }


def save_run_checkpoint(
    run_dir: Path, config: PPOConfig, seed: int, runner: RunnerState, keep: int
) -> Path:
    update = int(runner.update)
    path = Path(run_dir) / "checkpoints" / checkpoint_name(update * config.batch_size)
    save_checkpoint(path, runner, run_meta(config, seed, update))
    prune_checkpoints(run_dir, keep)
    return path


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
    """The runner state of the newest checkpoint of ``run_dir`` and its seed."""
    meta, arrays = read_checkpoint(latest_checkpoint(run_dir))
    template = ppo.init(jax.random.PRNGKey(0))
    runner = unflatten_named(template, arrays, "state")
    return jax.tree.map(jnp.asarray, runner), int(meta["seed"])


def _truncate_metrics(path: Path, update: int) -> None:
    """Keep the metric lines of updates ``<= update`` (the ones the checkpoint contains)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            break  # a line cut by a kill: everything after it is newer than the checkpoint
        if row.get("update", 0) <= update:
            kept.append(line + "\n")
    text = "".join(kept).encode()
    atomic_write_bytes(path, lambda f: f.write(text))


def load_run_config(run_dir: str | Path) -> PPOConfig:
    """The config a run directory was started with (from its newest checkpoint)."""
    meta, _ = read_checkpoint(latest_checkpoint(Path(run_dir)))
    return PPOConfig.from_dict(meta["config"])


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
) -> Policy:
    """Train one run of GPB PPO (or standard PPO if ``config.preference`` is set).

    With ``out``, writes ``run.json``, ``metrics.jsonl`` and checkpoints every
    ``checkpoint_every`` chunks (and at the end). With ``resume``, continues from the newest
    checkpoint in ``out`` (its config and seed win; ``config`` may be None) and ends exactly
    where an uninterrupted run would. ``trackers`` (``tracking.make_trackers``) receive every
    metrics row. Every ``eval_every`` updates (chunks are made no longer; 0: never) and at the
    end, ``evaluate`` (an ``Evaluation``, e.g. ``evaluation.mo.training_evaluation(32, 5)``: the
    ``eval/hypervolume`` and ``eval/eum`` at equally spaced preferences) adds its metrics to
    that update's row. The environment is built once, by the trainer, and the config validated
    against it. Returns the trained ``Policy``.
    """
    compilation_cache.enable()  # before the first compile (GPBPPO_COMPILATION_CACHE=0: off)
    if eval_every < 0 or (eval_every and evaluate is None):
        raise ValueError(f"eval_every={eval_every} needs an evaluate function (and must be >= 0)")
    if not eval_every:
        evaluate = None  # eval_every 0: never
    run_dir = Path(out) if out is not None else None
    if resume:
        if run_dir is None:
            raise ValueError("resume needs the run directory (out)")
        config = load_run_config(run_dir)
    if config is None:
        raise ValueError("a new run needs a config")
    ppo = make_trainer(config)
    if resume:
        runner, seed = _restore(run_dir, ppo)
        _truncate_metrics(run_dir / METRICS_FILE, int(runner.update))
    else:
        runner = ppo.init(jax.random.PRNGKey(seed))
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            text = json.dumps(run_meta(config, seed, 0), indent=2).encode()
            atomic_write_bytes(run_dir / RUN_FILE, lambda f: f.write(text))
            (run_dir / METRICS_FILE).write_text("")
            save_run_checkpoint(run_dir, config, seed, runner, keep)  # resumable from the start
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
                        save_run_checkpoint(run_dir, config, seed, runner, keep)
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
    skips runs that are already finished.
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
    A rerun skips runs that are already finished."""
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
    ppo = make_trainer(configs[0])
    total = ppo.config.num_updates
    finished = []
    for out in outs:
        try:
            meta, _ = read_checkpoint(latest_checkpoint(Path(out)))
            finished.append(meta["update"] == total)
        except ValueError:
            finished.append(False)
    if not all(finished):
        runners = ppo.init_many(keys, [c.preference for c in configs])
        chunk = chunk_length(total, chunk_updates)
        done = 0
        with tqdm(
            total=total * ppo.config.batch_size * len(outs),
            unit="step",
            unit_scale=True,
            disable=not progress,
            desc=f"train {len(outs)} runs",
            dynamic_ncols=True,
        ) as bar:
            while done < total:
                n = min(chunk, total - done)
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
                done += n
                bar.update(n * ppo.config.batch_size * len(outs))
    return [load_policy(out) for out in outs]
