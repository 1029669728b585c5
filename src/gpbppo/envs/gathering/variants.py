"""Gathering variants as data: validation, files (TOML or JSON) and the variants of a process.

A *variant* is a named ``GatheringSpec`` (docs/spec.md §1.7) with, optionally, the preference
each of its regions favours: ``region_preferences (R, K)``, the region shift's scenario data
(docs/spec.md §4.5), kept beside the spec rather than in it because it never changes the
dynamics. ``load_variant("four-regions.toml")`` reads one from a file (docs/variants.md);
``Variant.to_dict`` is its canonical form, what a run's ``run.json`` and checkpoints hold so
that a copied run directory loads in a new process without the file.

``register_variant`` names a variant in this process: the registry (``gpbppo.envs.registry``),
the trainer and every command then take the name as they take a preset id. A name is refused
when it is a preset's or has a version suffix (``-v0``), the form of the registered and
MO-Gymnasium ids, so a variant can never shadow another environment.

``validate_spec`` is the one check of a spec: every error is one ``ValueError`` line naming
the field and, for a map, its line (1-based, blank lines skipped) and column.

Only NumPy is imported here (no JAX): the NumPy twin and the Gymnasium face build from it.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpbppo.envs.gathering.layouts import (
    FREE,
    PRESETS,
    REGION_PREFERENCES,
    VERSION,
    WALL,
    GatheringSpec,
)
from gpbppo.envs.kinds import UnknownEnvironment

FILE_SUFFIXES = (".toml", ".json")
SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(GatheringSpec))
REQUIRED_FIELDS = ("height", "width", "num_objectives", "items_per_objective", "max_steps")
FILE_FIELDS = ("name", *SPEC_FIELDS, "region_preferences")
MAX_OBJECTIVES = 9  # one digit per item type in the ASCII layouts
SIMPLEX_TOL = 1e-6  # as gpbppo.preferences.SIMPLEX_TOL (that layer is above this one)
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_VERSIONED = re.compile(r".*-v\d+")

_REGISTERED: dict[str, Variant] = {}


@dataclass(frozen=True)
class Variant:
    """A named gathering variant.

    Attributes:
        name: how configs, runs and commands refer to it (``gpbppo train --env NAME`` once
            registered; a run stores it with the whole definition).
        spec: the environment (``GatheringSpec``; ``gpbppo.make(spec)`` builds it).
        region_preferences: ``(R, K)`` rows of the simplex, one per region of
            ``spec.region_map``, or None (then ``scenarios.region_preferences`` gives the
            uniform preference to a single-region variant and refuses one with regions).
    """

    name: str
    spec: GatheringSpec
    region_preferences: tuple[tuple[float, ...], ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The canonical JSON-ready form: ``name``, every ``GatheringSpec`` field (maps as lists
        of rows) and ``region_preferences`` (a list of rows or None)."""
        data: dict[str, Any] = {"name": self.name}
        for name in SPEC_FIELDS:
            value = getattr(self.spec, name)
            data[name] = list(value) if isinstance(value, tuple) else value
        prefs = self.region_preferences
        data["region_preferences"] = None if prefs is None else [list(row) for row in prefs]
        return data

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], source: str = "variant", default_name: str | None = None
    ) -> Variant:
        """A validated variant from its fields (a file's, or ``to_dict``'s). Without ``name``
        the variant is named ``default_name``, else after its content (``variant-<hash>``)."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a table of variant fields, got {data!r}")
        unknown = [key for key in data if key not in FILE_FIELDS]
        if unknown:
            close = difflib.get_close_matches(unknown[0], FILE_FIELDS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"{source}: unknown field {unknown[0]!r}{hint}; the fields are "
                f"{', '.join(FILE_FIELDS)}"
            )
        missing = [key for key in REQUIRED_FIELDS if key not in data]
        if missing:
            raise ValueError(f"{source}: missing field(s) {', '.join(missing)}")
        values = {key: data[key] for key in SPEC_FIELDS if key in data}
        for key in ("walls", "region_map"):
            if values.get(key) is not None:
                values[key] = map_rows(values[key], key, source)
        spec = GatheringSpec(**values)
        _, regions = validate_spec(spec, source)
        prefs = data.get("region_preferences")
        if prefs is not None:
            prefs = validate_region_preferences(
                prefs, int(regions.max()) + 1, spec.num_objectives, source
            )
        name = data.get("name")
        if name is None:
            name = default_name or content_name(spec, prefs)
        check_name(name, source)
        return cls(name, spec, prefs)


# ----------------------------------------------------------------------------- validation
def map_rows(value: Any, field: str, source: str = "variant") -> tuple[str, ...]:
    """A map given as one multi-line string or a list of strings -> its rows, stripped, blank
    lines dropped (so a TOML ``'''`` block may be indented and start on a new line)."""
    if isinstance(value, str):
        lines = value.splitlines()
    elif isinstance(value, list | tuple) and all(isinstance(row, str) for row in value):
        lines = list(value)
    else:
        raise ValueError(f"{source}: {field} must be a multi-line string or a list of strings")
    rows = tuple(line.strip() for line in lines if line.strip())
    if not rows:
        raise ValueError(f"{source}: {field} is empty")
    return rows


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_map(rows, field: str, height: int, width: int, allowed: str, what: str, source: str):
    if not isinstance(rows, tuple | list) or not all(isinstance(row, str) for row in rows):
        raise ValueError(f"{source}: {field} must be a tuple of strings (the map's rows)")
    if len(rows) != height:
        raise ValueError(f"{source}: {field} has {len(rows)} lines, expected height {height}")
    for line, row in enumerate(rows, start=1):
        if len(row) != width:
            raise ValueError(
                f"{source}: {field} line {line} ({row!r}) has {len(row)} characters, "
                f"expected width {width}"
            )
        for column, char in enumerate(row, start=1):
            if char not in allowed:
                raise ValueError(
                    f"{source}: {field} line {line} ({row!r}) column {column}: {char!r} is "
                    f"not {what}"
                )


def validate_spec(spec: GatheringSpec, source: str = "variant") -> tuple[np.ndarray, np.ndarray]:
    """Check ``spec``; return its ``walls (H, W)`` bool and ``regions (H, W)`` int32 maps.

    ``ValueError`` (one line: ``source``, the field, for a map the line and column) when a
    size is not a positive integer, ``num_objectives > 9``, a map's shape or characters are
    wrong (walls: ``.`` free, ``#`` wall; regions: digits), regions are not numbered
    ``0..R-1``, or fewer than ``1 + K n`` cells are free.
    """
    for name in REQUIRED_FIELDS:
        value = getattr(spec, name)
        if not _positive_int(value):
            raise ValueError(f"{source}: {name} must be a positive integer, got {value!r}")
    if spec.num_objectives > MAX_OBJECTIVES:
        raise ValueError(
            f"{source}: num_objectives must be at most {MAX_OBJECTIVES} (one digit per item "
            f"type), got {spec.num_objectives}"
        )
    if not isinstance(spec.description, str):
        raise ValueError(f"{source}: description must be a string, got {spec.description!r}")
    if not isinstance(spec.observe_time, bool):
        raise ValueError(f"{source}: observe_time must be true or false, got {spec.observe_time!r}")
    shape = (spec.height, spec.width)
    walls = np.zeros(shape, bool)
    if spec.walls is not None:
        _check_map(spec.walls, "walls", *shape, FREE + WALL, "'.' (free) or '#' (wall)", source)
        walls = np.array([[c == WALL for c in row] for row in spec.walls], bool)
    regions = np.zeros(shape, np.int32)
    if spec.region_map is not None:
        _check_map(spec.region_map, "region_map", *shape, "0123456789", "a region digit", source)
        regions = np.array([[int(c) for c in row] for row in spec.region_map], np.int32)
    num_regions = int(regions.max()) + 1
    missing = sorted(set(range(num_regions)) - set(np.unique(regions).tolist()))
    if missing:
        raise ValueError(
            f"{source}: region_map uses regions up to {num_regions - 1} but never region(s) "
            f"{missing}: number the regions 0..R-1"
        )
    free = int((~walls).sum())
    needed = 1 + spec.num_objectives * spec.items_per_objective
    if free < needed:
        raise ValueError(
            f"{source}: grid has {free} free cells but needs {needed} (1 agent + "
            f"{spec.num_objectives} x {spec.items_per_objective} items)"
        )
    return walls, regions


def validate_region_preferences(
    preferences: Any, num_regions: int, num_objectives: int, source: str = "variant"
) -> tuple[tuple[float, ...], ...]:
    """``preferences`` as ``R`` rows of ``K`` floats on the simplex, or a ``ValueError`` naming
    the region (row ``r`` is region ``r``, 0-based as in the region map)."""
    try:
        prefs = np.asarray(preferences, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: region_preferences must be rows of numbers") from None
    if prefs.shape != (num_regions, num_objectives):
        raise ValueError(
            f"{source}: region_preferences has shape {prefs.shape}, expected "
            f"({num_regions}, {num_objectives}): one preference over the {num_objectives} "
            f"objectives per region 0..{num_regions - 1}"
        )
    for region, row in enumerate(prefs):
        if not (np.isfinite(row).all() and (row >= 0).all() and abs(row.sum() - 1) <= SIMPLEX_TOL):
            raise ValueError(
                f"{source}: region_preferences row {region} (region {region}) {row.tolist()} "
                "is not on the simplex (entries >= 0 summing to 1)"
            )
    return tuple(tuple(float(v) for v in row) for row in prefs)


def check_name(name: Any, source: str = "variant") -> str:
    """``name`` if it can name a variant, else ``ValueError`` saying why."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            f"{source}: name {name!r} must be letters, digits, '_', '.' or '-' (no spaces or "
            "'/'), starting with a letter or digit"
        )
    if name in PRESETS or _VERSIONED.fullmatch(name) or is_variant_file(name):
        raise ValueError(
            f"{source}: name {name!r} is taken by the ids' forms: a variant name may not be a "
            "preset's, end in a version (-v0) or in .toml/.json"
        )
    return name


def content_name(spec: GatheringSpec, region_preferences=None) -> str:
    """``variant-<8 hex digits>``: a name that only this content gets (for unnamed specs)."""
    data = Variant("unnamed", spec, region_preferences).to_dict()
    del data["name"]
    digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    return f"variant-{digest[:8]}"


# ---------------------------------------------------------------------------------- files
def is_variant_file(value: Any) -> bool:
    """Whether ``value`` names a variant file (a path ending in .toml or .json)."""
    return isinstance(value, str | Path) and Path(value).suffix.lower() in FILE_SUFFIXES


def load_variant(path: str | Path) -> Variant:
    """Read and validate a variant file (TOML, or JSON with the same fields; docs/variants.md).
    Named by its ``name`` field, else by the file's stem."""
    path = Path(path)
    if path.suffix.lower() not in FILE_SUFFIXES:
        raise ValueError(f"variant file {path} must end in {' or '.join(FILE_SUFFIXES)}")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ValueError(f"variant file {path} cannot be read ({err.strerror})") from None
    try:
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not valid {path.suffix[1:].upper()} ({err})") from None
    return Variant.from_dict(data, str(path), default_name=path.stem)


# ------------------------------------------------------------------------------- registry
def register_variant(variant: Variant, overwrite: bool = False) -> Variant:
    """Name ``variant`` in this process (idempotent for the same definition). ``ValueError``
    when another definition holds the name, unless ``overwrite``."""
    check_name(variant.name)
    held = _REGISTERED.get(variant.name)
    if held is not None and held != variant and not overwrite:
        raise ValueError(
            f"a different variant is already registered as {variant.name!r} in this process; "
            "give this one another name (the file's `name` field), or register it with "
            "overwrite=True"
        )
    _REGISTERED[variant.name] = variant
    return variant


def registered_variant(name: str) -> Variant | None:
    """The variant registered as ``name`` in this process, or None."""
    return _REGISTERED.get(name)


def variant_names() -> list[str]:
    """The names of the variants registered in this process, in registration order."""
    return list(_REGISTERED)


def preset_name(env_id: str) -> str | None:
    """``"gather-2obj-v0"`` or ``"gather-2obj"`` -> ``"gather-2obj"``; None if no preset."""
    name = env_id.removesuffix(f"-{VERSION}")
    return name if name in PRESETS else None


def resolve_variant(env: Any) -> Variant:
    """The gathering variant ``env`` stands for, without registering it: a preset id or alias
    (named by the alias, with its region preferences), a registered name, a variant file, a
    dict of variant fields, a ``GatheringSpec`` or a ``Variant``. ``UnknownEnvironment`` for
    a string that is none of these."""
    if isinstance(env, Variant):
        return env
    if isinstance(env, GatheringSpec):
        validate_spec(env)
        return Variant(content_name(env), env)
    if isinstance(env, dict):
        return Variant.from_dict(env)
    if is_variant_file(env):
        return load_variant(env)
    if not isinstance(env, str):
        raise TypeError(
            "an environment is an id, a variant name or file, a dict of variant fields, a "
            f"GatheringSpec or a Variant; got {type(env).__name__}"
        )
    preset = preset_name(env)
    if preset is not None:
        return Variant(preset, PRESETS[preset], REGION_PREFERENCES[preset])
    if env in _REGISTERED:
        return _REGISTERED[env]
    known = [*PRESETS, *_REGISTERED]
    close = difflib.get_close_matches(env, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise UnknownEnvironment(
        f"{env!r} is not a gathering variant{hint} (presets and registered variants: "
        f"{', '.join(known)}; or a .toml/.json variant file)"
    )
