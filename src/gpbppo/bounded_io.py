"""Reading files that may be corrupt or hostile, within bounds: ``.npz`` members and JSON.

Checkpoints, demonstrations, experts files and request bodies come from outside the process.
Reading them must not let the file decide how much memory is allocated, or what runs:

- ``NpzArchive(path, what, max_bytes)`` lists an archive's members without reading them. A
  member's ``.npy`` header (shape, dtype) is read when it is first asked for (``spec``) and
  checked: no object dtype (which would need pickle), a dtype kind the caller allows, and a
  declared size that matches the archive entry's. ``archive[name]`` then reads that member's
  data only if it fits the byte budget left (``max_bytes`` over every member read), so an
  unexpected member is never read and a size is checked before anything is allocated.
- ``read_json(path, what, max_bytes)`` / ``parse_json(data, what)``: JSON of bounded size,
  nesting depth and integer length (Python's decoder would otherwise raise ``RecursionError``
  on a deep document and ``ValueError`` on an integer of thousands of digits).

Every refusal is a ``FileFormatError`` (a ``ValueError``, which the command line prints as one
line and exits 2 on) whose message names the file and what is wrong with it.
"""

from __future__ import annotations

import json
import math
import tokenize
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

MAX_MEMBERS = 100_000  # archive entries (a checkpoint has about a hundred)
MAX_NPY_HEADER = 10_000  # numpy's own default bound on a .npy header
MAX_JSON_DEPTH = 64  # the package's JSON files nest at most 6 deep (demonstrations)
MAX_JSON_DIGITS = 32  # digits of one JSON integer (a seed has at most 10)
# dtype kinds of plain numeric or text data: bool, signed, unsigned, float, complex, str, bytes
PLAIN_KINDS = "biufcUS"


class FileFormatError(ValueError):
    """A file is unreadable, malformed or over a size limit; the message names the file.

    ``problem`` is the message without the file's name ("is not an .npz archive ..."), for
    a caller that words the file its own way."""

    def __init__(self, message: str, problem: str | None = None):
        super().__init__(message)
        self.problem = problem or message


def _size_text(nbytes: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if nbytes >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{nbytes} bytes"


@dataclass(frozen=True)
class ArraySpec:
    """What a ``.npy`` member declares: its shape and dtype, and so its size in bytes."""

    shape: tuple[int, ...]
    dtype: np.dtype

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize  # Python ints: no overflow


class NpzArchive(Mapping):
    """The ``.npy`` members of an ``.npz`` archive, each read (bounded) only when looked up.

    ``what`` names the kind of file in messages ("checkpoint", "demonstrations file");
    ``max_bytes`` bounds the sum of the members read; ``kinds`` the dtype kinds accepted.
    Use as a context manager (or ``close``) to release the file.
    """

    def __init__(self, path: Path, what: str, max_bytes: int, kinds: str = PLAIN_KINDS):
        self.path, self.what, self.max_bytes, self.kinds = Path(path), what, max_bytes, kinds
        self._used = 0
        self._specs: dict[str, ArraySpec] = {}
        if not self.path.is_file():
            raise FileFormatError(f"no {what} file at {self.path}")
        if not zipfile.is_zipfile(self.path):
            raise self.error("is not an .npz archive (or it is truncated)")
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise self.error(f"is not a readable .npz archive ({err})") from err
        entries = self._zip.infolist()
        if len(entries) > MAX_MEMBERS:
            self.close()
            raise self.error(f"has {len(entries):,} archive entries (at most {MAX_MEMBERS:,})")
        self._entries = {
            e.filename[: -len(".npy")]: e for e in entries if e.filename.endswith(".npy")
        }

    # ------------------------------------------------------------------ errors
    def error(self, problem: str) -> FileFormatError:
        """A ``FileFormatError`` "<what> <path> <problem>"."""
        return FileFormatError(f"{self.what} {self.path} {problem}", problem)

    # ----------------------------------------------------------------- mapping
    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def spec(self, name: str) -> ArraySpec:
        """Shape and dtype member ``name`` declares, checked against its entry; no data read."""
        if name in self._specs:
            return self._specs[name]
        entry = self._entries.get(name)
        if entry is None:
            raise KeyError(name)
        try:
            with self._zip.open(entry) as handle:
                version = npy_format.read_magic(handle)
                if version == (1, 0):
                    header = npy_format.read_array_header_1_0(handle, MAX_NPY_HEADER)
                elif version in ((2, 0), (3, 0)):
                    header = npy_format.read_array_header_2_0(handle, MAX_NPY_HEADER)
                else:
                    raise ValueError(f"unknown .npy version {version}")
                offset = handle.tell()
        except _READ_ERRORS as err:
            raise self.error(f"has a corrupt member {name!r} ({err})") from err
        shape, _, dtype = header
        if dtype.hasobject or dtype.kind not in self.kinds:
            raise self.error(
                f"member {name!r} has dtype {dtype}; expected plain numbers"
                + (" or text" if "U" in self.kinds else "")
                + " (object arrays are refused: loading them could run code)"
            )
        spec = ArraySpec(tuple(int(n) for n in shape), dtype)
        if spec.nbytes != entry.file_size - offset:
            raise self.error(
                f"member {name!r} declares {spec.shape} {dtype} ({_size_text(spec.nbytes)}) "
                f"but holds {_size_text(max(entry.file_size - offset, 0))}"
            )
        self._specs[name] = spec
        return spec

    def __getitem__(self, name: str) -> np.ndarray:
        spec = self.spec(name)
        if self._used + spec.nbytes > self.max_bytes:
            raise self.error(
                f"member {name!r} is {spec.shape} {spec.dtype} ({_size_text(spec.nbytes)}), "
                f"over the {_size_text(self.max_bytes)} a {self.what} may hold"
            )
        try:
            with self._zip.open(self._entries[name]) as handle:
                value = npy_format.read_array(
                    handle, allow_pickle=False, max_header_size=MAX_NPY_HEADER
                )
        except _READ_ERRORS as err:
            raise self.error(f"has a corrupt member {name!r} ({err})") from err
        self._used += spec.nbytes
        return value

    # -------------------------------------------------------------- lifecycle
    def close(self) -> None:
        self._zip.close()

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# what reading a damaged member raises: zipfile's CRC check (BadZipFile), zlib on corrupt
# deflate data, numpy on a short or malformed header (ValueError, or SyntaxError and
# tokenize's TokenError from parsing its Python-literal text), zipfile on an unsupported
# compression (NotImplementedError) or an encrypted entry (RuntimeError)
_READ_ERRORS = (
    SyntaxError,
    tokenize.TokenError,
    OSError,
    ValueError,
    EOFError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
)


def _integer(max_digits: int, what: str):
    def parse(text: str) -> int:
        if len(text.lstrip("-")) > max_digits:
            raise FileFormatError(f"{what} holds an integer of {len(text)} digits")
        return int(text)

    return parse


def _depth(value) -> int:
    """Nesting depth of a decoded JSON value (a scalar is 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, depth + 1)
            stack.extend(
                (child, depth + 1) for child in (item.values() if isinstance(item, dict) else item)
            )
    return deepest


def parse_json(
    data: bytes | str,
    what: str,
    max_depth: int = MAX_JSON_DEPTH,
    max_digits: int = MAX_JSON_DIGITS,
):
    """``data`` decoded as JSON, or a ``FileFormatError`` starting with ``what`` (e.g. "experts
    file x.json") if it is not JSON, nests deeper than ``max_depth`` or holds an integer of
    more than ``max_digits`` digits."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        value = json.loads(text, parse_int=_integer(max_digits, what))
    except FileFormatError:
        raise
    except UnicodeDecodeError as err:
        raise FileFormatError(f"{what} is not UTF-8 text ({err.reason})") from err
    except json.JSONDecodeError as err:
        raise FileFormatError(f"{what} is not valid JSON ({err})") from err
    except RecursionError:  # the decoder recurses once per nesting level
        raise FileFormatError(f"{what} nests deeper than {max_depth} levels") from None
    except ValueError as err:  # e.g. a float literal Python cannot represent
        raise FileFormatError(f"{what} is not valid JSON ({err})") from err
    if _depth(value) > max_depth:
        raise FileFormatError(f"{what} nests deeper than {max_depth} levels")
    return value


def read_json(path: Path, what: str, max_bytes: int, max_depth: int = MAX_JSON_DEPTH):
    """The JSON document in ``path`` (at most ``max_bytes``), bounded as ``parse_json``."""
    path = Path(path)
    source = f"{what} {path}"
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise FileFormatError(
                f"{source} is {_size_text(size)}, over the {_size_text(max_bytes)} limit"
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise FileFormatError(f"no {what} at {path}") from None
    except IsADirectoryError:
        raise FileFormatError(f"{source} is a directory, not a file") from None
    except OSError as err:
        raise FileFormatError(f"cannot read {source} ({err.strerror or err})") from err
    return parse_json(data, source, max_depth)


__all__ = [
    "ArraySpec",
    "FileFormatError",
    "MAX_JSON_DEPTH",
    "NpzArchive",
    "PLAIN_KINDS",
    "parse_json",
    "read_json",
]
