"""Checkpoints without pickle: one ``.npz`` of named arrays plus a JSON header.

A checkpoint holds the full ``RunnerState`` (parameters, optimiser state, RNG key, env states,
counters) under ``state/<path>`` and a header ``__meta__`` (UTF-8 JSON as uint8) with the format
name and version, the full config, the env id, the seed and the step. Arrays are restored into
a template pytree by name, so loading never executes anything read from disk.

Reading is bounded (``gpbppo.bounded_io``): only the members a template names are read, each
after its declared shape and dtype were checked against the template and the size limit
(``MAX_CHECKPOINT_BYTES``), and the header is size- and depth-limited JSON. A template may be
abstract (``jax.eval_shape``), so a header asking for a huge model is refused before anything of
that size is allocated.
"""

from __future__ import annotations

import contextlib
import json
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

import jax
import numpy as np

from gpbppo.bounded_io import FileFormatError, NpzArchive, parse_json
from gpbppo.files import atomic_write_bytes

FORMAT = "gpbppo-checkpoint"
FORMAT_VERSION = 2  # 2: conv kernels stored (3, 3, C, F) under Conv3x3_i/kernel
META_KEY = "__meta__"
CHECKPOINT_DIR = "checkpoints"
# the most a checkpoint's members may hold, together (the thesis' model with its optimiser
# state and 16 environments is about 4 MB): bounds what any file, however crafted, makes us read
MAX_CHECKPOINT_BYTES = 1 << 30
MAX_HEADER_BYTES = 1 << 20

T = TypeVar("T")


class CheckpointError(FileFormatError):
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


def _leaf_spec(leaf) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of a template leaf: an array or an abstract ``jax.ShapeDtypeStruct``."""
    if hasattr(leaf, "shape") and hasattr(leaf, "dtype"):
        return tuple(leaf.shape), np.dtype(leaf.dtype)
    value = np.asarray(leaf)
    return value.shape, value.dtype


def _array_spec(arrays: Mapping, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """Declared shape and dtype of ``arrays[name]``, without reading it from an archive."""
    if isinstance(arrays, NpzArchive):
        spec = arrays.spec(name)
        return spec.shape, spec.dtype
    value = np.asarray(arrays[name])
    return value.shape, value.dtype


def check_named(
    template: Any, arrays: Mapping, prefix: str, defaults: Mapping | None = None
) -> None:
    """Check that ``arrays`` (or ``defaults``, for names it lacks) holds an array of the right
    shape and dtype for every leaf of ``template`` (arrays or ``jax.ShapeDtypeStruct``s),
    reading no array data from an archive; ``CheckpointError`` naming the first mismatch."""
    defaults = defaults or {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(template)[0]:
        name = f"{prefix}/{_path_name(path)}"
        if name in arrays:
            shape, dtype = _array_spec(arrays, name)
        elif name in defaults:
            continue
        else:
            raise CheckpointError(f"checkpoint lacks array {name!r}; it does not match this model")
        expected_shape, expected_dtype = _leaf_spec(leaf)
        if shape != expected_shape or dtype != expected_dtype:
            raise CheckpointError(
                f"array {name!r} has shape {shape} {dtype}, expected "
                f"{expected_shape} {expected_dtype}: the checkpoint does not match this model"
            )


def unflatten_named(
    template: Any, arrays: Mapping, prefix: str, defaults: Mapping | None = None
) -> Any:
    """Fill ``template``'s structure with ``arrays`` by name; shapes and dtypes must match.

    ``template``'s leaves may be abstract (``jax.eval_shape``); ``arrays`` may be a lazy
    ``NpzArchive``, of which only the template's names are read, each after its declared
    shape was checked (``check_named``). ``defaults`` supplies names ``arrays`` lacks (fields
    added to the state since a checkpoint was written). Arrays the template has no leaf for
    are ignored: checkpoints of earlier versions (whose runner state also held
    ``fixed_preference``) load into today's state."""
    check_named(template, arrays, prefix, defaults)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    for path, _ in leaves:
        name = f"{prefix}/{_path_name(path)}"
        restored.append(np.asarray(arrays[name] if name in arrays else defaults[name]))
    return jax.tree_util.tree_unflatten(treedef, restored)


def require_finite(tree: Any, file: Path, prefix: str = "state") -> None:
    """``CheckpointError`` naming the first float array of ``tree`` holding NaN or infinity:
    a diverged or corrupted model, which would otherwise act on garbage confidently."""
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        value = np.asarray(leaf)
        if np.issubdtype(value.dtype, np.inexact) and not np.isfinite(value).all():
            raise CheckpointError(
                f"{file} holds non-finite values (NaN or infinity) in "
                f"{prefix}/{_path_name(path)}: the model diverged or the file is corrupt"
            )


def save_checkpoint(path: Path, state: Any, meta: dict) -> Path:
    """Write ``state`` (any pytree) and ``meta`` atomically to ``path`` (``.npz``)."""
    path = Path(path)
    header = {"format": FORMAT, "version": FORMAT_VERSION, **meta}
    arrays = flatten_named(jax.device_get(state), "state")
    arrays[META_KEY] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    atomic_write_bytes(path, lambda handle: np.savez(handle, **arrays))
    return path


def _read_header(path: Path, archive: NpzArchive) -> dict:
    if META_KEY not in archive:
        raise CheckpointError(f"{path} is not a gpbppo checkpoint (no header)")
    with _as_checkpoint_errors():
        spec = archive.spec(META_KEY)
    if len(spec.shape) != 1 or spec.dtype != np.uint8 or spec.nbytes > MAX_HEADER_BYTES:
        raise CheckpointError(
            f"{path} has a corrupt header (expected at most {MAX_HEADER_BYTES} bytes of "
            f"UTF-8 JSON, got {spec.shape} {spec.dtype})"
        )
    try:
        meta = parse_json(archive[META_KEY].tobytes(), "its header")
    except FileFormatError as err:
        raise CheckpointError(f"{path} has a corrupt header: {err}") from err
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a gpbppo checkpoint")
    if meta.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {meta.get('version')!r}; this gpbppo reads "
            f"version {FORMAT_VERSION}"
        )
    return meta


def open_checkpoint(path: Path) -> tuple[dict, NpzArchive]:
    """``(meta, archive)`` of a checkpoint file: its validated header and its members, each
    read only when looked up (bounded by ``MAX_CHECKPOINT_BYTES``); close the archive after
    use. ``CheckpointError`` for a missing, foreign, corrupt or unknown-version file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        archive = NpzArchive(path, "checkpoint", MAX_CHECKPOINT_BYTES)
    except FileFormatError as err:
        raise CheckpointError(
            f"{path} is not a readable gpbppo checkpoint: it {err.problem}"
        ) from err
    try:
        return _read_header(path, archive), archive
    except BaseException:
        archive.close()
        raise


def read_checkpoint(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """``(meta, arrays)`` of a checkpoint file, every array member read (within
    ``MAX_CHECKPOINT_BYTES``); ``CheckpointError`` otherwise. Loaders that know which arrays
    they need use ``open_checkpoint`` or ``read_latest_checkpoint``, which read only those."""
    meta, archive = open_checkpoint(path)
    with archive, _as_checkpoint_errors():
        return meta, {name: archive[name] for name in archive if name != META_KEY}


@contextlib.contextmanager
def _as_checkpoint_errors() -> Iterator[None]:
    """Raise a ``FileFormatError`` of a checkpoint's member as a ``CheckpointError``."""
    try:
        yield
    except CheckpointError:
        raise
    except FileFormatError as err:  # a corrupt member, one over the limit, an object dtype
        raise CheckpointError(str(err)) from err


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

    ``arrays`` is the checkpoint's lazy ``NpzArchive``, open while ``validate`` runs: only the
    members it looks up are read (``unflatten_named``), and a ``FileFormatError`` it raises
    counts as a bad checkpoint.

    ``path`` is a checkpoint file (read as is, no fallback) or a run directory, whose
    checkpoints are tried newest first: one that ``read_checkpoint`` or ``validate`` rejects
    (``CheckpointError``) is skipped with a ``warnings.warn`` naming it, so a checkpoint left
    corrupt (a disk error, a copy cut short) costs the updates since the previous one instead
    of the run. Without ``validate`` the result is ``(meta, arrays)``. If none is good, the
    newest one's error is raised."""
    path = Path(path)
    check = validate or (lambda file, meta, arrays: (meta, dict(arrays)))

    def read(file: Path):
        meta, archive = open_checkpoint(file)
        with archive, _as_checkpoint_errors():
            return check(file, meta, archive)

    if path.is_file():
        return path, read(path)
    if not path.exists():
        raise CheckpointError(f"no run directory or checkpoint at {path}")
    found = list_checkpoints(path)
    if not found:
        raise CheckpointError(f"{path} holds no checkpoint (expected {CHECKPOINT_DIR}/step_*.npz)")
    skipped: list[tuple[Path, CheckpointError]] = []
    for file in reversed(found):
        try:
            result = read(file)
        except CheckpointError as err:
            skipped.append((file, err))
            continue
        for bad, err in skipped:  # named once a good one is found: the fallback happened
            warnings.warn(
                f"skipping checkpoint {bad}: {err}; falling back to the older {file.name}",
                stacklevel=2,
            )
        return file, result
    newest = skipped[0][1]
    if len(skipped) == 1:
        raise newest
    raise CheckpointError(
        f"{newest}; none of the {len(skipped) - 1} older checkpoints is good either"
    )


def checkpoint_step(path: Path) -> int:
    """The environment step a checkpoint file was written at, from its name
    (``checkpoint_name``); ``CheckpointError`` for a name of another form."""
    stem = Path(path).stem
    digits = stem.removeprefix("step_")
    if digits == stem or not digits.isdigit():
        raise CheckpointError(f"{path} is not named like a checkpoint (step_<step>.npz)")
    return int(digits)


def milestone_checkpoints(files: list[Path], every: int) -> list[Path]:
    """The checkpoints of ``files`` (oldest first) that are the oldest at or past a multiple of
    ``every`` steps (0, ``every``, ``2 every``, ...): the points of a learning curve.

    A file is one iff a multiple lies in ``(previous file's step, its step]``. The choice is
    stable under pruning: deleting a file that is not one never moves a multiple into another
    file's interval (the deleted file's interval held none), so what was kept stays kept."""
    if every < 1:
        return []
    kept, previous = [], -1
    for file in files:
        step = checkpoint_step(file)
        if step // every > previous // every:
            kept.append(file)
        previous = step
    return kept


def prune_checkpoints(run_dir: Path, keep: int, keep_every: int = 0) -> None:
    """Delete all but the ``keep`` newest checkpoints and, with ``keep_every`` > 0, the
    milestones (``milestone_checkpoints``): one checkpoint per ``keep_every`` steps, for a
    learning curve (``gpbppo eval curve``)."""
    found = list_checkpoints(run_dir)
    kept = set(found[-keep:]) | set(milestone_checkpoints(found, keep_every))
    for old in found:
        if old not in kept:
            old.unlink(missing_ok=True)
