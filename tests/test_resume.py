"""Resumable training: a run killed with SIGKILL and resumed ends bit for bit where an
uninterrupted run ends; a kill during a checkpoint write leaves the previous one loadable."""

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest
from conftest import TINY as TINY_BASE

from gpbppo.checkpoint import checkpoint_name, latest_checkpoint, list_checkpoints, read_checkpoint
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.training import TrainingDiverged, train

TINY = {**TINY_BASE, "total_steps": 64 * 24}

SCRIPT = textwrap.dedent(
    """
    import sys
    from gpbppo.ppo import PPOConfig
    from gpbppo.training import train
    train(PPOConfig(**{tiny!r}), seed=5, out=sys.argv[1], chunk_updates=2, progress=False)
    """
)


def metrics_without_timing(run_dir):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "charts/SPS"} for row in rows]


def final_arrays(run_dir):
    _, arrays = read_checkpoint(latest_checkpoint(run_dir))
    return arrays


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    train(PPOConfig(**TINY), seed=5, out=out, chunk_updates=2, progress=False)
    return out


def test_sigkill_at_a_random_moment_then_resume_is_bit_identical(reference, tmp_path):
    out = tmp_path / "killed"
    script = SCRIPT.format(tiny=TINY)
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)])
    # wait for the first checkpoint, then kill at a random moment of the remaining run
    deadline = time.time() + 300
    while not list_checkpoints(out) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(random.uniform(0.0, 1.5))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = read_checkpoint(latest_checkpoint(out))[0]["update"]
    train(None, out=out, chunk_updates=2, progress=False, resume=True)
    a, b = final_arrays(reference), final_arrays(out)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert metrics_without_timing(reference) == metrics_without_timing(out)
    assert killed_at <= 24


def test_kill_during_checkpoint_write_keeps_previous_loadable(tmp_path):
    out = tmp_path / "run"
    train(PPOConfig(**TINY), seed=5, out=out, chunk_updates=2, progress=False)
    good = latest_checkpoint(out)
    # a write interrupted before its rename leaves only a temporary file behind
    partial = good.parent / f".{good.name}.abc.tmp"
    partial.write_bytes(good.read_bytes()[:1000])
    assert latest_checkpoint(out) == good
    load_policy(out)


def test_kill_inside_save_with_sigkill(tmp_path):
    """SIGKILL a process while it writes a large checkpoint: the old one must still load."""
    out = tmp_path / "run"
    train(PPOConfig(**TINY), seed=5, out=out, chunk_updates=2, progress=False)
    before = latest_checkpoint(out)
    script = textwrap.dedent(
        """
        import sys, numpy as np
        from pathlib import Path
        from gpbppo.checkpoint import save_checkpoint
        big = {"x": np.zeros((64, 1024, 1024), np.float32)}   # 256 MiB: the write takes a while
        print("writing", flush=True)
        save_checkpoint(Path(sys.argv[1]) / "checkpoints" / "step_999999999999.npz", big, {})
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(out)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert latest_checkpoint(out) == before  # the unfinished file never got its name
    load_policy(out)


def test_resume_of_a_finished_run_changes_nothing(reference, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    train(None, out=copy, progress=False, resume=True)
    assert metrics_without_timing(copy) == metrics_without_timing(reference)


def test_a_checkpoint_of_an_earlier_version_loads_and_resumes_bit_identically(reference, tmp_path):
    """Checkpoints written before the runner state dropped ``fixed_preference`` (a 1/K
    placeholder for GPB PPO) hold that array too: it is ignored, and the run resumes to the
    uninterrupted run's end."""
    import shutil

    copy = tmp_path / "old"
    shutil.copytree(reference, copy)
    *_, resume_from, _, _ = list_checkpoints(copy)  # update 20 of 24: a run killed there
    for later in list_checkpoints(copy)[-2:]:
        later.unlink()
    with np.load(resume_from) as data:
        arrays = {name: data[name] for name in data.files}
    assert "state/fixed_preference" not in arrays
    arrays["state/fixed_preference"] = np.full(2, 0.5, np.float32)  # as earlier versions wrote
    np.savez(resume_from, **arrays)
    assert load_policy(copy).meta["update"] == 20
    train(None, out=copy, progress=False, resume=True)
    a, b = final_arrays(reference), final_arrays(copy)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert metrics_without_timing(copy) == metrics_without_timing(reference)


def test_non_finite_loss_stops_training_and_keeps_last_checkpoint(tmp_path):
    out = tmp_path / "nan"
    # a huge learning rate makes the parameters overflow within a few updates
    config = PPOConfig(**{**TINY, "learning_rate": 1e30, "max_grad_norm": 1e30})
    with pytest.raises(TrainingDiverged, match="non-finite"):
        train(config, seed=0, out=out, chunk_updates=1, progress=False)
    policy = load_policy(out)  # the last good checkpoint
    leaves = jax.tree.leaves(policy.params)
    assert all(np.isfinite(np.asarray(x)).all() for x in leaves)


def test_resume_falls_back_past_a_corrupt_newest_checkpoint(reference, tmp_path):
    """A newest checkpoint left corrupt is skipped with a warning; the run resumes from the
    previous one and still ends bit for bit where the uninterrupted run ends."""
    import shutil

    copy = tmp_path / "corrupt"
    shutil.copytree(reference, copy)
    newest = list_checkpoints(copy)[-1]
    newest.write_bytes(newest.read_bytes()[:2000])
    with pytest.warns(UserWarning, match=f"skipping checkpoint {newest}"):
        train(None, out=copy, chunk_updates=2, progress=False, resume=True)
    a, b = final_arrays(reference), final_arrays(copy)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert metrics_without_timing(copy) == metrics_without_timing(reference)


def test_resume_refuses_a_checkpoint_of_another_run(reference, tmp_path):
    import shutil

    from gpbppo.run_dir import RunDirError

    copy = tmp_path / "mixed"
    shutil.copytree(reference, copy)
    run_file = copy / "run.json"
    meta = json.loads(run_file.read_text())
    meta["config"]["gamma"] = 0.5  # run.json of another run than its checkpoints
    run_file.write_text(json.dumps(meta))
    before = {p.name: p.read_bytes() for p in list_checkpoints(copy)}
    with pytest.raises(RunDirError, match="not a checkpoint of the run"):
        train(None, out=copy, progress=False, resume=True)
    assert {p.name: p.read_bytes() for p in list_checkpoints(copy)} == before


def test_a_new_run_of_another_config_is_refused_unless_forced(reference, tmp_path):
    import shutil

    from gpbppo.run_dir import RunDirError

    copy = tmp_path / "taken"
    shutil.copytree(reference, copy)
    other = PPOConfig(**{**TINY, "gamma": 0.9})
    with pytest.raises(RunDirError, match="--force"):
        train(other, seed=5, out=copy, progress=False)
    with pytest.raises(RunDirError, match="--force"):
        train(PPOConfig(**TINY), seed=6, out=copy, progress=False)
    assert metrics_without_timing(copy) == metrics_without_timing(reference)


def test_a_stack_of_runs_killed_part_way_resumes_from_its_checkpoints(tmp_path, monkeypatch):
    """``train_seeds`` (a sweep's task) interrupted after its first chunk: the rerun goes on
    from each run's checkpoint, not from update 0, and ends where an uninterrupted stack ends."""
    from gpbppo import training
    from gpbppo.ppo.train import PPO

    config, seeds = PPOConfig(**TINY), [3, 4]
    whole = [tmp_path / "whole" / str(s) for s in seeds]
    training.train_seeds(config, seeds, whole, chunk_updates=8, progress=False)

    run_many, calls = PPO.run_many, []

    def killed_after_one_chunk(self, runners, n):
        calls.append(n)
        if len(calls) > 1:
            raise KeyboardInterrupt  # the kill, after the first chunk's checkpoints
        return run_many(self, runners, n)

    parts = [tmp_path / "parts" / str(s) for s in seeds]
    monkeypatch.setattr(PPO, "run_many", killed_after_one_chunk)
    with pytest.raises(KeyboardInterrupt):
        training.train_seeds(config, seeds, parts, chunk_updates=8, progress=False)
    first = checkpoint_name(8 * config.batch_size)
    assert [latest_checkpoint(p).name for p in parts] == [first, first]

    calls.clear()
    monkeypatch.setattr(
        PPO, "run_many", lambda self, r, n: (calls.append(n), run_many(self, r, n))[1]
    )
    monkeypatch.setattr(PPO, "init_many", lambda *a, **k: pytest.fail("started again from 0"))
    training.train_seeds(config, seeds, parts, chunk_updates=8, progress=False)
    assert sum(calls) == config.num_updates - 8
    for done, part in zip(whole, parts, strict=True):
        a, b = final_arrays(done), final_arrays(part)
        assert a.keys() == b.keys()
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        assert metrics_without_timing(done) == metrics_without_timing(part)


def test_each_run_of_a_stack_is_a_run_directory_that_train_resumes(tmp_path):
    """``train_seeds`` writes each run's ``run.json`` (its seed and the step reached), as
    ``train`` does, so ``train --resume`` continues a sweep's run: finished, it trains nothing
    and returns the same policy."""
    from gpbppo import training
    from gpbppo.ppo.train import PPO

    config, seeds = PPOConfig(**TINY), [3, 4]
    outs = [tmp_path / str(s) for s in seeds]
    policies = training.train_seeds(config, seeds, outs, chunk_updates=8, progress=False)
    for seed, out in zip(seeds, outs, strict=True):
        meta = json.loads((out / "run.json").read_text())
        assert meta["seed"] == seed
        assert meta["step"] == config.num_updates * config.batch_size
    before = final_arrays(outs[0])
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(PPO, "run", lambda *a, **k: pytest.fail("a finished run trained again"))
        resumed = train(None, out=outs[0], resume=True, progress=False)
    np.testing.assert_array_equal(
        jax.tree.leaves(resumed.params)[0], jax.tree.leaves(policies[0].params)[0]
    )
    assert final_arrays(outs[0]).keys() == before.keys()
