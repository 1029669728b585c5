"""Checkpoints without pickle: one ``.npz`` of named arrays plus a JSON header.

A checkpoint holds the full ``RunnerState`` (parameters, optimiser state, RNG key, env states,
counters) under ``state/<path>`` and a header ``__meta__`` (UTF-8 JSON as uint8) with the format
name and version, the full config, the env id, the seed and the step. Arrays are restored into
a template pytree by name, so loading never executes anything read from disk.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import jax
import numpy as np

from gpbppo.files import atomic_write_bytes

FORMAT = "gpbppo-checkpoint"
FORMAT_VERSION = 2  # 2: conv kernels stored (3, 3, C, F) under Conv3x3_i/kernel
META_KEY = "__meta__"
CHECKPOINT_DIR = "checkpoints"

T = TypeVar("T")


class CheckpointError(ValueError):
    """A file is missing, not a gpbppo checkpoint, of an unknown version, or corrupt."""


def _path_name(path) -> str:
    parts = []
    for entry in path:
        if isinstance(entry, jax.tree_util.DictKey):
            parts.append(str(entry.key))
        elif isinstance(entry, jax.tree_util.GetAttrKey):
            parts.append(entry.name)
        elif isinstance(entry, jax.tree_util.SequenceKey):
            parts.append(str(entry.idx))
        else:
            parts.append(str(entry))
    return "/".join(parts)


def flatten_named(tree: Any, prefix: str) -> dict[str, np.ndarray]:
    """``{prefix/path: array}`` for every leaf of ``tree``."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {f"{prefix}/{_path_name(path)}": np.asarray(leaf) for path, leaf in leaves}


def unflatten_named(template: Any, arrays: dict[str, np.ndarray], prefix: str) -> Any:
    """Fill ``template``'s structure with ``arrays`` by name; shapes and dtypes must match.

    Arrays the template has no leaf for are ignored: checkpoints of earlier versions (whose
    runner state also held ``fixed_preference``) load into today's state."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    for path, leaf in leaves:
        name = f"{prefix}/{_path_name(path)}"
        if name not in arrays:
            raise CheckpointError(f"checkpoint lacks array {name!r}; it does not match this model")
        value = arrays[name]
        expected = np.asarray(leaf)
        if value.shape != expected.shape or value.dtype != expected.dtype:
            raise CheckpointError(
                f"array {name!r} has shape {value.shape} {value.dtype}, expected "
                f"{expected.shape} {expected.dtype}: the checkpoint does not match this model"
            )
        restored.append(value)
    return jax.tree_util.tree_unflatten(treedef, restored)


def save_checkpoint(path: Path, state: Any, meta: dict) -> Path:
    """Write ``state`` (any pytree) and ``meta`` atomically to ``path`` (``.npz``)."""
    path = Path(path)
    header = {"format": FORMAT, "version": FORMAT_VERSION, **meta}
    arrays = flatten_named(jax.device_get(state), "state")
    arrays[META_KEY] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    atomic_write_bytes(path, lambda handle: np.savez(handle, **arrays))
    return path


def read_checkpoint(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """``(meta, arrays)`` of a checkpoint file, validated; ``CheckpointError`` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    if not zipfile.is_zipfile(path):  # before np.load, which would try other formats
        raise CheckpointError(
            f"{path} is not a readable gpbppo checkpoint (not an .npz archive, or truncated)"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            if META_KEY not in data.files:
                raise CheckpointError(f"{path} is not a gpbppo checkpoint (no header)")
            arrays = {name: data[name] for name in data.files}
    except CheckpointError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise CheckpointError(f"{path} is not a readable gpbppo checkpoint ({err})") from err
    try:
        meta = json.loads(arrays.pop(META_KEY).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path} has a corrupt header") from err
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a gpbppo checkpoint")
    if meta.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {meta.get('version')!r}; this gpbppo reads "
            f"version {FORMAT_VERSION}"
        )
    return meta, arrays


def checkpoint_name(step: int) -> str:
    return f"step_{step:012d}.npz"


def list_checkpoints(run_dir: Path) -> list[Path]:
    """Checkpoint files of a run directory, oldest first."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    return sorted(folder.glob("step_*.npz")) if folder.is_dir() else []


def latest_checkpoint(path: Path) -> Path:
    """``path`` itself if it is a file, else the newest checkpoint of the run directory that
    reads and validates (a corrupt newer one is skipped with a warning naming it)."""
    return read_latest_checkpoint(path)[0]


def read_latest_checkpoint(
    path: Path, validate: Callable[[Path, dict, dict[str, np.ndarray]], T] | None = None
) -> tuple[Path, T]:
    """``(file, validate(file, meta, arrays))`` of the newest good checkpoint of ``path``.

    ``path`` is a checkpoint file (read as is, no fallback) or a run directory, whose
    checkpoints are tried newest first: one that ``read_checkpoint`` or ``validate`` rejects
    (``CheckpointError``) is skipped with a ``warnings.warn`` naming it, so a checkpoint left
    corrupt (a disk error, a copy cut short) costs the updates since the previous one instead
    of the run. Without ``validate`` the result is ``(meta, arrays)``. If none is good, the
    newest one's error is raised."""
    path = Path(path)
    check = validate or (lambda file, meta, arrays: (meta, arrays))
    if path.is_file():
        return path, check(path, *read_checkpoint(path))
    if not path.exists():
        raise CheckpointError(f"no run directory or checkpoint at {path}")
    found = list_checkpoints(path)
    if not found:
        raise CheckpointError(f"{path} holds no checkpoint (expected {CHECKPOINT_DIR}/step_*.npz)")
    first_error = None
    for file in reversed(found):
        try:
            result = check(file, *read_checkpoint(file))
        except CheckpointError as err:
            first_error = first_error or err
            warnings.warn(
                f"skipping checkpoint {file}: {err}; falling back to the previous one",
                stacklevel=2,
            )
            continue
        return file, result
    raise first_error


def prune_checkpoints(run_dir: Path, keep: int) -> None:
    """Delete all but the ``keep`` newest checkpoints."""
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
