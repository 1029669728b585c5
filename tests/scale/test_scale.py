"""Scale-out: the task runner (skip, retry, report), sweeps and split evaluation, in process
and on an embedded 2-CPU Ray instance, with the same results on both."""

import csv
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import reinstate_faulthandler

from gpbppo.evaluation.rollout import evaluate
from gpbppo.scale.runner import LocalBackend, Task, make_backend, run_tasks
from gpbppo.scale.study import evaluate_in_blocks
from gpbppo.scale.sweep import point_name, sweep

TINY = {
    "num_envs": 4,
    "num_steps": 16,
    "num_minibatches": 2,
    "num_epochs": 2,
    "conv_features": (8,),
    "trunk_features": 16,
    "head_features": 16,
}


# task functions: module-level so that Ray can run them (pickled by value, see `ray_backend`)
def write_value(path: str, value: int) -> int:
    Path(path).write_text(str(value))
    return value


def flaky(marker: str, out: str) -> str:
    """Fails on its first attempt (the marker does not exist yet), succeeds on the next."""
    if not Path(marker).exists():
        Path(marker).write_text("failed once")
        raise RuntimeError("first attempt fails")
    Path(out).write_text("ok")
    return "ok"


def always_fails(out: str) -> None:
    raise ValueError("this task is broken")


def xla_flags() -> str:
    return os.environ.get("XLA_FLAGS", "")


@pytest.fixture(scope="module")
def ray_backend(request):
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    backend = make_backend("ray", num_cpus=2, retries=2)
    yield backend
    ray.shutdown()
    reinstate_faulthandler(request.config)


def tasks_for(tmp: Path) -> list[Task]:
    return [
        Task("one", write_value, {"path": str(tmp / "one"), "value": 1}, (tmp / "one",)),
        Task("flaky", flaky, {"marker": str(tmp / "m"), "out": str(tmp / "f")}, (tmp / "f",)),
        Task("broken", always_fails, {"out": str(tmp / "b")}, (tmp / "b",)),
        Task("two", write_value, {"path": str(tmp / "two"), "value": 2}, (tmp / "two",)),
    ]


@pytest.mark.parametrize("kind", ["local", "ray"])
def test_runner_retries_reports_and_skips(kind, tmp_path, request):
    backend = LocalBackend(retries=2) if kind == "local" else request.getfixturevalue("ray_backend")
    report = run_tasks(tasks_for(tmp_path), backend, progress=False)
    assert report.results == {"one": 1, "flaky": "ok", "two": 2}  # the rest completed
    assert list(report.failed) == ["broken"] and "this task is broken" in report.failed["broken"]
    assert (tmp_path / "f").read_text() == "ok"  # retried after its first failure
    if kind == "local":
        assert report.attempts == {"one": 1, "flaky": 2, "broken": 3, "two": 1}
    with pytest.raises(RuntimeError, match="1 task\\(s\\) failed: broken"):
        report.raise_if_failed()
    again = run_tasks(tasks_for(tmp_path), backend, progress=False)
    assert sorted(again.skipped) == ["flaky", "one", "two"]  # finished tasks are never redone
    assert list(again.results) == []


def test_ray_tasks_keep_the_callers_xla_flags_and_run_on_one_thread(ray_backend):
    """A one-core Ray task turns XLA:CPU's thread pool off: added to the caller's XLA flags
    (here conftest's optimisation level), not in place of them."""
    report = run_tasks([Task("flags", xla_flags)], ray_backend, progress=False)
    flags = report.results["flags"].split()
    assert "--xla_cpu_multi_thread_eigen=false" in flags
    assert set(os.environ["XLA_FLAGS"].split()) < set(flags)


_SQUARE = jax.jit(lambda x: x * x)


def compile_square(size: int) -> int:
    """A task that compiles a program: one more entry in ``_SQUARE``'s cache."""
    _SQUARE(jax.numpy.ones(size)).block_until_ready()
    return _SQUARE._cache_size()


def test_each_task_leaves_no_compiled_program_behind():
    """A process runs task after task (a sweep's arms): each one's compiled programs are
    dropped when it ends, or a few dozen distinct configs reach the kernel's cap on memory
    mappings and the process dies inside a compile (``runner.release_compiled_programs``)."""
    tasks = [Task(f"n{n}", compile_square, {"size": n}) for n in (3, 4)]
    report = run_tasks(tasks, LocalBackend(retries=0), progress=False)
    assert report.results == {"n3": 1, "n4": 1}  # without the release: 1, then 2
    assert _SQUARE._cache_size() == 0


def test_runner_rejects_duplicate_names_and_bad_backends(tmp_path):
    task = Task("a", write_value, {"path": str(tmp_path / "a"), "value": 1}, (tmp_path / "a",))
    with pytest.raises(ValueError, match="unique"):
        run_tasks([task, task], LocalBackend(), progress=False)
    with pytest.raises(ValueError, match="backend must be"):
        make_backend("spark")


def test_point_name():
    assert point_name({"learning_rate": 1e-3, "num_envs": 8}) == "learning_rate=0.001,num_envs=8"


def _rows(out: Path) -> list[dict]:
    with open(out / "sweep.csv") as handle:
        return [{k: v for k, v in r.items() if k != "run"} for r in csv.DictReader(handle)]


SWEEP = dict(
    env_id="gather-2obj",
    steps=1024,
    grid={"learning_rate": [1e-3, 1e12]},  # 1e12 diverges: that task fails for good
    seeds=[0, 1],
    episodes=10,
    base=TINY,
    progress=False,
)  # one task per point: its two seeds vmapped in one program


def test_sweep_reports_a_failed_task_and_never_redoes_a_finished_one(tmp_path, capsys):
    shown = {**SWEEP, "progress": True}
    summary = sweep(out=tmp_path / "local", backend=LocalBackend(retries=1), **shown)
    bars = capsys.readouterr().err
    assert "tasks:" in bars and "train 2 runs:" in bars  # a task's training shows its bar
    assert [r["seed"] for r in _rows(tmp_path / "local")] == ["0", "1"]  # the healthy point
    assert list(summary["failed"]) == ["learning_rate=1e+12/seeds=0+1"]
    assert "TrainingDiverged" in summary["failed"]["learning_rate=1e+12/seeds=0+1"]
    assert [p["point"] for p in summary["points"]] == ["learning_rate=0.001"]
    saved = json.loads((tmp_path / "local" / "sweep.json").read_text())
    assert saved["backend"] == "local" and len(saved["tasks"]) == 2
    rerun = sweep(out=tmp_path / "local", backend=LocalBackend(retries=0), **SWEEP)
    assert rerun["skipped"] == ["learning_rate=0.001/seeds=0+1"]  # never redone


@pytest.mark.slow  # six minutes on 2 cores: every Ray worker imports JAX and compiles afresh
def test_sweep_same_results_on_ray_and_local(tmp_path, ray_backend):
    local = sweep(out=tmp_path / "local", backend=LocalBackend(retries=1), **SWEEP)
    ray = sweep(out=tmp_path / "ray", backend=make_backend("ray", retries=1), **SWEEP)
    assert _rows(tmp_path / "local") == _rows(tmp_path / "ray")  # same seeds, same numbers
    for summary in (local, ray):
        assert list(summary["failed"]) == ["learning_rate=1e+12/seeds=0+1"]
    saved = json.loads((tmp_path / "ray" / "sweep.json").read_text())
    assert saved["backend"] == "ray" and len(saved["tasks"]) == 2
    rerun = sweep(out=tmp_path / "ray", backend=ray_backend, **SWEEP)
    assert rerun["skipped"] == ["learning_rate=0.001/seeds=0+1"]  # never redone


def test_evaluation_in_blocks_equals_one_evaluation(tmp_path, ray_backend):
    from gpbppo.ppo import PPOConfig
    from gpbppo.training import train

    train(
        PPOConfig(env_id="gather-2obj", total_steps=128, **TINY),
        out=tmp_path / "run",
        progress=False,
    )
    from gpbppo.policy import load_policy

    policy = load_policy(tmp_path / "run")
    prefs = np.linspace([1.0, 0.0], [0.0, 1.0], 7).astype(np.float32)
    whole = evaluate(policy, prefs, 3, jax.random.PRNGKey(5))
    split = evaluate_in_blocks(tmp_path / "run", prefs, 3, 5, 3, tmp_path / "blocks", ray_backend)
    np.testing.assert_array_equal(split.objective_rewards, whole.objective_rewards)
    np.testing.assert_array_equal(split.rewards_to_last_gain, whole.rewards_to_last_gain)
    np.testing.assert_array_equal(split.returns, whole.returns)
    part = evaluate(policy, prefs[4:], 3, jax.random.PRNGKey(5), first_index=4)
    np.testing.assert_array_equal(part.objective_rewards, whole.objective_rewards[4:])


def test_evaluation_in_blocks_reads_blocks_written_before_the_items_to_the_last_gain(tmp_path):
    """A resumed evaluation whose finished blocks lack ``rewards_to_last_gain`` (written by an
    earlier version) still returns their results, without that field; no block runs again."""
    work = tmp_path / "blocks"
    work.mkdir()
    prefs = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]], np.float32)
    for b, (lo, hi) in enumerate([(0, 2), (2, 3)]):
        np.savez(
            work / f"block-{b:03d}-of-002.npz",
            returns=np.full((hi - lo, 4), b, np.float32),
            objective_rewards=np.zeros((hi - lo, 4, 2), np.float32),
        )
    results = evaluate_in_blocks(tmp_path / "no-run", prefs, 4, 0, 2, work, LocalBackend())
    assert results.rewards_to_last_gain is None
    np.testing.assert_array_equal(results.returns[:, 0], [0, 0, 1])


def test_sweep_cli_local(tmp_path, capsys):
    from gpbppo.cli import main

    args = [
        "sweep",
        "--steps",
        "512",
        "--seeds",
        "3",
        "--episodes",
        "4",
        "--backend",
        "local",
        "--grid",
        "ent_coef=0.0,0.02",
        "--preference",
        "1,0",
        "--preference",
        "0.5,0.5",
        "--out",
        str(tmp_path),
    ]
    for item in (
        "num_envs=4",
        "num_steps=16",
        "num_minibatches=2",
        "num_epochs=1",
        "conv_features=8",
        "trunk_features=16",
        "head_features=16",
    ):
        args += ["--set", item]
    assert main(args + ["--quiet"]) == 0
    out = capsys.readouterr().out
    assert "ent_coef=0 " in out and "ent_coef=0.02" in out
    assert "of the optimum of the same episodes on average" in out
    rows = _rows(tmp_path)
    assert len(rows) == 2
    for row in rows:  # the paired optimum per preference, and the items collected
        fractions = [float(row[f"fraction@{w}"]) for w in ("[1,0]", "[0.5,0.5]")]
        assert all(0.0 <= f <= 1.0 for f in fractions)
        assert float(row["min_fraction"]) == min(fractions)
        assert len(row["items@[1,0]"].split("/")) == 2
        items, to_gain = (
            [float(v) for v in row[f"{name}@[1,0]"].split("/")]
            for name in ("items", "to_last_gain")
        )
        assert to_gain[0] == items[0] and 0 <= to_gain[1] <= items[1]  # [1,0]: all of objective 1
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert summary["preferences"] == [[1.0, 0.0], [0.5, 0.5]] and summary["preset"] == "thesis"
    # the report reads the sweep's own files: one seed per arm, so no interval and no test
    assert main(["sweep-report", str(tmp_path), "--out", str(tmp_path / "report")]) == 0
    report = (tmp_path / "report" / "report.md").read_text()
    film = next(ln for ln in report.splitlines() if ln.startswith("| `ent_coef=0.02` | 1 |"))
    assert f"{100 * float(rows[1]['fraction@[1,0]']):.1f}" in film
    # the comparison names the arm and the baseline it is measured against
    assert "| `ent_coef=0.02` | `ent_coef=0` | mean | " in report
    assert "--grid ent_coef=0,0.02" in report
    # ... and names the command that made it, so it can be remade from the sweep's files
    assert f"gpbppo sweep-report {tmp_path} --out {tmp_path / 'report'} --title Ablation" in report
    # the fraction of a run is its evaluation against the optimum of the same episodes
    from gpbppo.evaluation.paired import evaluation_optimum, paired_fraction
    from gpbppo.policy import load_policy

    with open(tmp_path / "sweep.csv") as handle:
        run = next(csv.DictReader(handle))["run"]
    policy = load_policy(run)
    key = jax.random.PRNGKey(0)
    results = evaluate(policy, np.array([[1.0, 0.0], [0.5, 0.5]], np.float32), 4, key)
    expected = paired_fraction(results.returns, evaluation_optimum(policy, results, key).returns)
    np.testing.assert_allclose(
        [float(rows[0]["fraction@[1,0]"]), float(rows[0]["fraction@[0.5,0.5]"])],
        expected.fraction,
        rtol=1e-6,
    )
    assert main(["sweep", "--grid", "lr=1", "--out", str(tmp_path), "--backend", "local"]) == 2
    assert "unknown config field" in capsys.readouterr().err
