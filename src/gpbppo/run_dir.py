"""A run directory's files and the checks on them: ``run.json`` (the config, seed and step a
run records), ``metrics.jsonl``, the checkpoints a run saves, claiming a directory for a new run
and reading a run's config back. The training loop (``gpbppo.training``) writes them; the CLI
reads them.

    runs/NAME/
      run.json              config, seed, env id, package version, the step reached
      metrics.jsonl         {"update", "step", "charts/episodic_return", "losses/...", ...}
      checkpoints/step_*.npz  the full RunnerState (newest ``keep`` kept)
      .lock                 flock held (with the trainer's PID) while a process trains it
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from gpbppo._version import __version__
from gpbppo.bounded_io import read_json
from gpbppo.checkpoint import (
    CheckpointError,
    checkpoint_name,
    list_checkpoints,
    prune_checkpoints,
    read_latest_checkpoint,
    save_checkpoint,
)
from gpbppo.files import atomic_write_bytes, atomic_write_text
from gpbppo.policy import config_from_header
from gpbppo.ppo.config import PPOConfig
from gpbppo.ppo.state import RunnerState

RUN_FILE = "run.json"
MAX_RUN_FILE_BYTES = 1 << 20
METRICS_FILE = "metrics.jsonl"
# what a run writes into its directory, cleared when a new run replaces it (``force``)
TRACKER_DIRS = ("tensorboard", "wandb")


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
    run_dir: Path,
    config: PPOConfig,
    seed: int,
    runner: RunnerState,
    keep: int,
    keep_every: int = 0,
) -> Path:
    """Write ``runner``'s checkpoint, then keep the ``keep`` newest and, with ``keep_every``,
    one per ``keep_every`` steps (``checkpoint.prune_checkpoints``)."""
    update = int(runner.update)
    path = Path(run_dir) / "checkpoints" / checkpoint_name(update * config.batch_size)
    save_checkpoint(path, runner, run_meta(config, seed, update))
    prune_checkpoints(run_dir, keep, keep_every)
    return path


class RunDirError(ValueError):
    """A run directory that holds another run, or a resume that does not match its run."""


def read_run_file(run_dir: Path) -> dict | None:
    """``run.json`` of ``run_dir`` (None if absent); ``RunDirError`` if unreadable."""
    path = Path(run_dir) / RUN_FILE
    if not path.exists():
        return None
    try:  # bounded: a run.json is a few KB; a deep or huge one is refused, not recursed into
        meta = read_json(path, "run file", MAX_RUN_FILE_BYTES)
        if not isinstance(meta, dict):
            raise ValueError("not a JSON object")
        return meta
    except ValueError as err:
        raise RunDirError(f"{path} cannot be read ({err})") from err


def same_run(meta: dict, config: PPOConfig, seed: int) -> bool:
    try:
        return PPOConfig.from_dict(meta["config"]) == config and int(meta["seed"]) == seed
    except (KeyError, TypeError, ValueError):
        return False


def same_config(a: dict, b: dict) -> bool:
    """Whether two headers (``run.json``, a checkpoint's) record one config and environment;
    compared as ``PPOConfig``s, so fields added since with their defaults do not differ."""
    try:
        same = PPOConfig.from_dict(a["config"]) == PPOConfig.from_dict(b["config"])
    except (KeyError, TypeError, ValueError):
        return False
    return same and a.get("env_id") == b.get("env_id")


def claim_run_dir(run_dir: str | Path, config: PPOConfig, seed: int, force: bool = False) -> None:
    """Make ``run_dir`` ready for a new run of ``config`` at ``seed``: clear what an earlier
    run left there (``run.json``, metrics, checkpoints, tracker logs).

    Refused (``RunDirError``, one line naming ``--resume`` and ``--force``) if it holds another
    run: a ``run.json`` of another config or seed, or checkpoints without one. The same run
    started again is allowed (it starts from scratch). ``force`` replaces any run. Call it
    holding the directory's ``run_lock``, before trackers open their logs in it."""
    run_dir = Path(run_dir)
    held = [run_dir / RUN_FILE, run_dir / METRICS_FILE, *list_checkpoints(run_dir)]
    if not any(path.exists() for path in held):
        return  # nothing of a run here (a new or already cleared directory): nothing to clear
    if not force:
        try:
            meta = read_run_file(run_dir)
        except RunDirError as err:
            raise RunDirError(f"{err}; pass --force to replace that run") from None
        if meta is None and list_checkpoints(run_dir):
            raise RunDirError(
                f"{run_dir} holds checkpoints of an earlier run; continue it with "
                f"`gpbppo train --resume {run_dir}`, or pass --force to replace it"
            )
        if meta is not None and not same_run(meta, config, seed):
            raise RunDirError(
                f"{run_dir} already holds a run of {meta.get('env_id', '?')} (seed "
                f"{meta.get('seed', '?')}) with another config or seed; continue it with "
                f"`gpbppo train --resume {run_dir}`, or pass --force to replace it"
            )
    for path in held:
        path.unlink(missing_ok=True)
    for name in TRACKER_DIRS:
        shutil.rmtree(run_dir / name, ignore_errors=True)


def write_run_file(
    run_dir: Path, config: PPOConfig, seed: int, update: int, keep_every: int = 0
) -> None:
    """``run.json``: ``run_meta`` and, when the run keeps milestone checkpoints, ``keep_every``
    (what a resumed run keeps doing unless told otherwise)."""
    meta = run_meta(config, seed, update)
    if keep_every:
        meta["keep_every"] = keep_every
    atomic_write_text(run_dir / RUN_FILE, json.dumps(meta, indent=2))


def recorded_keep_every(run_dir: Path) -> int:
    """The ``keep_every`` a run's ``run.json`` records (0 where none: it kept no milestones)."""
    value = (read_run_file(run_dir) or {}).get("keep_every", 0)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise RunDirError(f"{run_dir / RUN_FILE}: keep_every must be an integer >= 0")
    return value


def header_seed(file: Path, meta: dict) -> int:
    """The seed a checkpoint's header records; ``CheckpointError`` if it has none."""
    seed = meta.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**32:
        raise CheckpointError(
            f"{file} has no valid seed in its header (expected an integer in [0, 2^32), "
            f"got {seed!r})"
        )
    return seed


def truncate_metrics(path: Path, update: int) -> None:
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
    atomic_write_bytes(path, "".join(kept).encode())


def load_run_config(run_dir: str | Path) -> PPOConfig:
    """The config a run directory was started with (from its newest good checkpoint)."""
    # the header alone: type-checked and validated (config_from_header), no array read
    return read_latest_checkpoint(run_path(run_dir), _config_of)[1]


def _config_of(file: Path, meta: dict, arrays) -> PPOConfig:
    config = config_from_header(file, meta)
    header_seed(file, meta)
    return config


def run_path(out: str | Path) -> Path:
    """``out`` as a run directory; an empty name (which would mean the current directory) is
    refused."""
    if not str(out).strip():
        raise ValueError("the run directory is empty; name one (e.g. runs/NAME)")
    return Path(out)
