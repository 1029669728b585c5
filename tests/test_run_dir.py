"""A run directory is one run: a lock while training (a second trainer is refused with the
holder's PID), no other run written over it without ``--force``, every output written
atomically (a SIGKILL mid-write leaves the old or the new complete file), stale temporaries
cleaned, files created with the umask's mode."""

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import warnings

import pytest

from gpbppo.files import (
    RunLocked,
    atomic_write_bytes,
    atomic_write_text,
    clean_stale_temporaries,
    run_lock,
)

# a tiny run through the command line: 16 updates of 4 envs x 16 steps, a small network
TINY_FLAGS = [
    "--steps", "1024", "--num-envs", "4", "--quiet",
    "--set", "num_steps=16", "--set", "num_minibatches=2", "--set", "num_epochs=1",
    "--set", "conv_features=[8]", "--set", "trunk_features=16", "--set", "head_features=16",
]  # fmt: skip


def gpbppo(*args: str) -> list[str]:
    return [sys.executable, "-m", "gpbppo.cli", *args]


def metric_updates(run_dir) -> list[int]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [json.loads(line)["update"] for line in lines]


# ---------------------------------------------------------------------------------------------
# atomic writes


def test_written_files_get_the_umask_mode_not_mkstemp(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "hello")
        atomic_write_bytes(tmp_path / "b.bin", lambda f: f.write(b"\x00\x01"))
    finally:
        os.umask(old)
    for name in ("a.txt", "b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o640, name
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]  # no temporaries


def test_a_failing_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.json"
    atomic_write_text(target, "old")

    def fail(handle):
        handle.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_bytes(target, fail)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_clean_stale_temporaries_removes_only_temporaries(tmp_path):
    keep = ["run.json", "metrics.jsonl", ".lock", "notes.tmp", ".hidden"]
    stale = [".run.json.k2j3_x.tmp", ".step_000000000256.npz.abc.tmp"]
    for name in keep + stale:
        (tmp_path / name).write_text("x")
    removed = clean_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted(stale)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)
    assert clean_stale_temporaries(tmp_path / "missing") == []


# each kind of output: a writer called with version 1 or 2, and a reader that says which
# version a file holds (raising if it is not a complete one)
WRITERS = {
    "text": (
        "from gpbppo.files import atomic_write_text\n"
        "def write(path, v): atomic_write_text(path, str(v) * 3_000_000)",
        "def read(path):\n"
        "    text = path.read_text(); assert set(text) == {text[0]} and len(text) == 3_000_000\n"
        "    return int(text[0])",
    ),
    "results csv": (
        "from gpbppo.results_io import write_csv\n"
        "def write(path, v): write_csv(path, [{'v': v, 'x': [v] * 20} for _ in range(20000)])",
        "from gpbppo.results_io import read_csv\n"
        "def read(path):\n"
        "    rows = read_csv(path); assert len(rows) == 20000\n"
        "    (v,) = {r['v'] for r in rows}; assert all(r['x_19'] == v for r in rows)\n"
        "    return int(v)",
    ),
    "results json": (
        "from gpbppo.results_io import write_json\n"
        "def write(path, v): write_json(path, {'v': v, 'rows': [v] * 300000})",
        "import json\n"
        "def read(path):\n"
        "    data = json.loads(path.read_text()); assert data['rows'] == [data['v']] * 300000\n"
        "    return data['v']",
    ),
    "checkpoint": (
        "import numpy as np\n"
        "from gpbppo.checkpoint import save_checkpoint\n"
        "def write(path, v):\n"
        "    save_checkpoint(path, {'x': np.full((4, 1024, 1024), v, np.float32)}, {'v': v})",
        "import numpy as np\n"
        "from gpbppo.checkpoint import read_checkpoint\n"
        "def read(path):\n"
        "    meta, arrays = read_checkpoint(path)\n"
        "    assert (arrays['state/x'] == meta['v']).all()\n"
        "    return meta['v']",
    ),
}

LOOP = """
import sys
from pathlib import Path
{writer}
path = Path(sys.argv[1])
write(path, 1)
print("ready", flush=True)
v = 1
while True:
    v = 3 - v
    write(path, v)
"""


@pytest.mark.parametrize("kind", list(WRITERS))
def test_sigkill_during_a_write_leaves_the_old_or_the_new_complete_file(kind, tmp_path):
    """A process rewrites one file in a loop (each version complete and recognisable) and is
    killed at arbitrary moments: the file is always a whole version, never a mix."""
    writer, reader = WRITERS[kind]
    namespace: dict = {}
    exec(reader, namespace)
    read = namespace["read"]
    target = tmp_path / ("out.npz" if kind == "checkpoint" else "out.dat")
    seen = set()
    for delay in (0.05, 0.2, 0.35, 0.6):
        proc = subprocess.Popen(
            [sys.executable, "-c", LOOP.format(writer=writer), str(target)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        seen.add(read(target))
        clean_stale_temporaries(tmp_path)  # what the next writer of the folder does
        assert [p.name for p in tmp_path.iterdir()] == [target.name]
    assert seen <= {1, 2}


# ---------------------------------------------------------------------------------------------
# the run lock

HOLDER = """
import sys, time
from gpbppo.files import run_lock
with run_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(600)
"""


def test_the_lock_names_its_holder_and_dies_with_it(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "locked"
        with pytest.raises(RunLocked, match=f"PID {proc.pid}"), run_lock(tmp_path):
            pass
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # a crash: the kernel releases the flock
        proc.wait()
    with run_lock(tmp_path), run_lock(tmp_path):  # free again, and re-entrant in one process
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())
    assert (tmp_path / ".lock").read_text() == ""


def test_a_run_refused_before_its_first_file_leaves_no_folder(tmp_path, capsys):
    """The run directory the lock created goes again when nothing but the lock was written
    (a preference the environment does not take is refused once the trainer builds it); a
    folder that existed before, or holds anything else, stays."""
    from gpbppo.cli import main

    argv = ["train", "--preference", "0.2,0.3,0.5", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "new" / "run")]) == 2
    assert "has 3 entries" in capsys.readouterr().err
    assert not (tmp_path / "new" / "run").exists()
    (tmp_path / "mine").mkdir()
    with run_lock(tmp_path / "mine"):
        pass
    assert (tmp_path / "mine").is_dir()
    with run_lock(tmp_path / "kept") as folder:
        (folder / "notes.txt").write_text("written")
    assert (tmp_path / "kept" / "notes.txt").exists()


# ---------------------------------------------------------------------------------------------
# one run per directory, through `gpbppo train`


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two `gpbppo train` into one --out at once: the second is refused naming the first's
    PID while the first trains; returns (run dir, first's pid, second's result)."""
    out = tmp_path_factory.mktemp("concurrent") / "run"
    first = subprocess.Popen(
        gpbppo("train", "--out", str(out), "--seed", "0", *TINY_FLAGS),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock = out / ".lock"
    deadline = time.time() + 120
    while time.time() < deadline and first.poll() is None:
        if lock.exists() and lock.read_text().strip() == str(first.pid):
            break
        time.sleep(0.05)
    assert first.poll() is None, first.communicate()
    second = subprocess.run(
        gpbppo("train", "--out", str(out), "--seed", "0", *TINY_FLAGS),
        capture_output=True,
        text=True,
        timeout=300,
    )
    first_out, first_err = first.communicate(timeout=600)
    assert first.returncode == 0, first_err
    return out, first.pid, second


def test_a_second_concurrent_trainer_is_refused_naming_the_pid(trained):
    out, pid, second = trained
    assert second.returncode == 2
    assert f"PID {pid}" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1  # one line, no traceback
    # the first run is whole: every update once, run.json at the final step
    assert metric_updates(out) == list(range(1, 17))
    meta = json.loads((out / "run.json").read_text())
    assert meta["step"] == 1024 and meta["update"] == 16 and meta["seed"] == 0


def test_another_run_into_an_existing_one_is_refused_and_force_replaces_it(trained, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained[0], out)
    before = {p.name: p.read_bytes() for p in (out / "checkpoints").iterdir()}
    refused = subprocess.run(
        gpbppo("train", "--out", str(out), "--seed", "1", *TINY_FLAGS),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert refused.returncode == 2
    assert "--resume" in refused.stderr and "--force" in refused.stderr
    assert {p.name: p.read_bytes() for p in (out / "checkpoints").iterdir()} == before
    assert json.loads((out / "run.json").read_text())["seed"] == 0
    # a temporary a killed writer left behind is cleaned when the run directory is opened
    stale = out / "checkpoints" / ".step_000000000512.npz.x1y2.tmp"
    stale.write_bytes(b"partial")
    forced = subprocess.run(
        gpbppo("train", "--out", str(out), "--seed", "1", "--force", *TINY_FLAGS),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert forced.returncode == 0, forced.stderr
    assert not stale.exists()
    meta = json.loads((out / "run.json").read_text())
    assert meta["seed"] == 1 and meta["step"] == 1024
    assert metric_updates(out) == list(range(1, 17))
    # the old run's checkpoints are gone: the newest is the new run's
    from gpbppo.checkpoint import latest_checkpoint, read_checkpoint

    assert read_checkpoint(latest_checkpoint(out))[0]["seed"] == 1


def test_empty_run_directory_names_are_refused(tmp_path, monkeypatch, capsys):
    from gpbppo.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["train", "--out", "", *TINY_FLAGS]) == 2
    assert "--out is empty" in capsys.readouterr().err
    assert main(["train", "--resume", ""]) == 2
    assert "--resume is empty" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_eval_does_not_create_out_for_a_bad_run(tmp_path, capsys):
    from gpbppo.cli import main

    out = tmp_path / "results"
    assert main(["eval", "front", str(tmp_path / "no-such-run"), "--out", str(out)]) == 2
    assert "no run directory" in capsys.readouterr().err
    assert not out.exists()


def test_a_crash_empty_sweep_eval_file_counts_as_not_done(tmp_path):
    from gpbppo.scale.runner import Task
    from gpbppo.scale.sweep import EVAL_FILE, _discard_unreadable

    empty, whole = tmp_path / "a" / EVAL_FILE, tmp_path / "b" / EVAL_FILE
    empty.parent.mkdir()
    empty.write_text("")  # what a crash during a non-atomic write left
    atomic_write_text(whole, json.dumps({"seed": 0, "mean_return": 1.0}))
    tasks = [Task("a", print, {}, (empty,)), Task("b", print, {}, (whole,))]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for task in tasks:
            _discard_unreadable(task.outputs)
    assert [str(w.message) for w in caught] == [
        f"{empty} is not a complete result; its task runs again"
    ]
    assert [task.done() for task in tasks] == [False, True]
