"""Property-based fuzzing of the file loaders (hypothesis): random bytes, truncated and
corrupted archives and hostile headers either load or are refused with a ``ValueError`` (which
the command line prints as one line and exits 2 on) whose message is one line naming the file;
no other exception escapes, and nothing is allocated beyond the loaders' limits.

Loaders: checkpoints (``load_policy``, ``training.load_run_config``), demonstrations
(``load_demonstrations``), run.json (``training.read_run_file``), explorer fronts
(``explorer.app.load_front``) and JSON bodies (``bounded_io.parse_json``).
``test_report_counts`` prints how many inputs each loader was given.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import TINY
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpbppo.alignment.demos import load_demonstrations, record_demonstrations, save_demonstrations
from gpbppo.bounded_io import parse_json
from gpbppo.checkpoint import META_KEY, list_checkpoints, read_checkpoint
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.factory import make_trainer
from gpbppo.run_dir import load_run_config, read_run_file, save_run_checkpoint, write_run_file

COUNTS: Counter = Counter()
FUZZ = settings(
    max_examples=30,  # per loader test: about a minute for the module on 2 busy cores
    deadline=None,
    database=None,  # nothing written outside pytest's temporary folders
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
# conftest's tiny network, shorter: these runs only need to exist
TINY_NET = {**TINY, "total_steps": 512, "num_epochs": 1}
JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, Path]:
    """A good checkpoint (of a run never trained) and a good demonstrations file."""
    root = tmp_path_factory.mktemp("fuzz_loaders")
    config = PPOConfig(**TINY_NET)
    ppo = make_trainer(config)
    runner = ppo.init(jax.random.PRNGKey(0))
    save_run_checkpoint(root / "run", config, 0, runner, keep=1)
    write_run_file(root / "run", config, 0, 0)
    policy = load_policy(root / "run")
    demos = record_demonstrations(policy, [0.5, 0.5], 2, jax.random.PRNGKey(0))
    return {
        "root": root,
        "checkpoint": list_checkpoints(root / "run")[-1],
        "npz": save_demonstrations(root / "demos.npz", demos),
        "json": save_demonstrations(root / "demos.json", demos),
    }


def refused_or_loaded(load, path: Path, loader: str) -> None:
    """``load(path)`` returns, or raises a ``ValueError`` of one line naming ``path``."""
    COUNTS[loader] += 1
    try:
        load(path)
    except ValueError as err:
        message = str(err)
        assert "\n" not in message, message
        assert path.name in message, message


def damaged(data: bytes, mode: str, where: int, noise: bytes) -> bytes:
    """``data`` cut at, or overwritten with ``noise`` from, a position."""
    at = where % max(len(data), 1)
    if mode == "truncate":
        return data[:at]
    return data[:at] + noise + data[at + len(noise) :]


DAMAGE = st.tuples(
    st.sampled_from(["truncate", "overwrite"]),
    st.integers(min_value=0, max_value=2**20),
    st.binary(min_size=1, max_size=16),
)


@FUZZ
@given(data=st.binary(max_size=4096))
def test_random_bytes(data, originals, tmp_path_factory):
    folder = tmp_path_factory.mktemp("bytes")
    for suffix, load, loader in (
        (".npz", load_policy, "checkpoint: random bytes"),
        (".npz", load_demonstrations, "demonstrations .npz: random bytes"),
        (".json", load_demonstrations, "demonstrations .json: random bytes"),
    ):
        path = folder / f"file{suffix}"
        path.write_bytes(data)
        refused_or_loaded(load, path, loader)
    run = folder / "run"
    run.mkdir()
    (run / "run.json").write_bytes(data)
    refused_or_loaded(
        lambda path: read_run_file(path.parent), run / "run.json", "run.json: random bytes"
    )


@FUZZ
@given(damage=DAMAGE)
def test_truncated_and_corrupted_archives(damage, originals, tmp_path_factory):
    folder = tmp_path_factory.mktemp("damaged")
    for name, load, loader in (
        ("checkpoint", load_policy, "checkpoint: truncated or corrupted"),
        ("npz", load_demonstrations, "demonstrations .npz: truncated or corrupted"),
        ("json", load_demonstrations, "demonstrations .json: truncated or corrupted"),
    ):
        source = originals[name]
        path = folder / source.name
        path.write_bytes(damaged(source.read_bytes(), *damage))
        refused_or_loaded(load, path, loader)


@FUZZ
@given(
    field=st.sampled_from(sorted(PPOConfig().to_dict())),
    value=JSON,
    drop=st.sampled_from([None, "config", "seed", "format", "version"]),
)
def test_hostile_checkpoint_headers(field, value, drop, originals, tmp_path_factory):
    meta, arrays = read_checkpoint(originals["checkpoint"])
    meta = {**meta, "config": {**meta["config"], field: value}}
    if drop:
        meta.pop(drop)
    run = tmp_path_factory.mktemp("header")
    (run / "checkpoints").mkdir()
    path = run / "checkpoints" / originals["checkpoint"].name
    np.savez(path, **arrays, **{META_KEY: np.frombuffer(json.dumps(meta).encode(), np.uint8)})
    refused_or_loaded(load_policy, path, "checkpoint: hostile header")
    refused_or_loaded(
        lambda p: load_run_config(p.parent.parent), path, "run config: hostile header"
    )


@FUZZ
@given(
    fields=st.dictionaries(
        st.sampled_from(["env_id", "observations", "actions", "mask", "preference"]),
        JSON,
        max_size=5,
    )
)
def test_hostile_demonstration_fields(fields, originals, tmp_path_factory):
    good = json.loads(originals["json"].read_text())
    path = tmp_path_factory.mktemp("demos") / "demos.json"
    path.write_text(json.dumps({**good, **fields}))
    refused_or_loaded(load_demonstrations, path, "demonstrations: hostile fields")


@FUZZ
@given(
    rows=st.lists(
        st.lists(st.one_of(st.text(max_size=6), st.floats().map(repr)), max_size=6), max_size=5
    ),
    header=st.sampled_from(["", "index,preference_0,preference_1,objective_0,objective_1\n"]),
)
def test_hostile_front_files(rows, header, originals, tmp_path_factory):
    from gpbppo.explorer.app import load_front

    path = tmp_path_factory.mktemp("front") / "front.csv"
    path.write_text(header + "\n".join(",".join(row) for row in rows))
    refused_or_loaded(lambda p: load_front(p, 2), path, "explorer front")


@FUZZ
@given(
    data=st.one_of(
        st.binary(max_size=256),
        JSON.map(lambda v: json.dumps(v).encode()),
        st.integers(1, 5000).map(lambda n: b"[" * n),
    )
)
def test_hostile_json_bodies(data):
    COUNTS["JSON body"] += 1
    try:
        parse_json(data, "body", max_depth=8, max_digits=12)
    except ValueError as err:
        assert "\n" not in str(err) and str(err).startswith("body")


@pytest.mark.parametrize(
    "header",
    [b"{'descr': '<f4", b"{'descr': '<f4', 'fortran_order': False, 'shape': (", b"\xff" * 20],
)
def test_a_member_header_that_does_not_parse(header, tmp_path):
    """Found by the fuzzing above: numpy parses a .npy header as a Python literal, and a cut
    one raises SyntaxError or tokenize's TokenError, which must be refused like the rest."""
    import zipfile

    data = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header
    path = tmp_path / "demos.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("observations.npy", data)
    with pytest.raises(ValueError, match="has a corrupt member 'observations'"):
        load_demonstrations(path)


def test_report_counts(capsys):
    """The generated inputs per loader (for the closing note; the suite runs this last)."""
    with capsys.disabled():
        print("\nfuzzed loader inputs:", dict(COUNTS), "total", sum(COUNTS.values()))
    assert sum(COUNTS.values()) > 0
