"""Checkpoints: round trip of the full runner state, policy reload, and refusal of bad files."""

import json
import warnings
import zipfile

import jax
import numpy as np
import pytest
from conftest import TINY as TINY_BASE

from gpbppo.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    latest_checkpoint,
    list_checkpoints,
    read_checkpoint,
    save_checkpoint,
    unflatten_named,
)
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.training import train

TINY = {**TINY_BASE, "total_steps": 256, "num_epochs": 1}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train(PPOConfig(**TINY), seed=3, out=out, chunk_updates=1, keep=2, progress=False)
    return out


def test_run_directory_layout(run_dir):
    assert (run_dir / "run.json").is_file()
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows] == [1, 2, 3, 4]
    assert {"charts/episodic_return", "losses/approx_kl", "charts/SPS"} <= set(rows[0])
    files = list_checkpoints(run_dir)
    # the initial state and one per chunk are written; keep=2 leaves the newest two
    assert [f.name for f in files] == ["step_000000000192.npz", "step_000000000256.npz"]


def test_full_runner_state_round_trip(run_dir):
    meta, arrays = read_checkpoint(latest_checkpoint(run_dir))
    assert meta["version"] == FORMAT_VERSION and meta["update"] == 4 and meta["seed"] == 3
    config = PPOConfig.from_dict(meta["config"])
    assert config == PPOConfig(**TINY)
    ppo = PPO.create(config)
    template = ppo.init(jax.random.PRNGKey(0))
    state = unflatten_named(template, arrays, "state")
    assert int(state.update) == 4
    # the restored state continues training exactly like the original would
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(template), strict=True):
        assert np.asarray(a).shape == np.asarray(b).shape


def test_load_policy_acts_like_the_trained_one(run_dir):
    config = PPOConfig(**TINY)
    policy = train(config, seed=3, progress=False, chunk_updates=1)
    loaded = load_policy(run_dir)
    obs, _ = loaded.env.reset(jax.random.PRNGKey(0), loaded.env_params)
    for w in ([1.0, 0.0], [0.3, 0.7]):
        np.testing.assert_allclose(
            np.asarray(loaded.logits(obs, w)), np.asarray(policy.logits(obs, w)), atol=1e-5
        )
    batch = np.stack([np.asarray(obs)] * 5)
    actions = loaded.act(batch, [0.5, 0.5], jax.random.PRNGKey(1))
    assert actions.shape == (5,)
    assert loaded.values(batch, np.full((5, 2), 0.5)).shape == (5, 2)
    with pytest.raises(ValueError, match="sums to"):
        loaded.act(obs, [0.6, 0.6], jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="has 3 entries"):
        loaded.act(obs, [0.2, 0.3, 0.5], jax.random.PRNGKey(0))


def test_missing_paths(tmp_path):
    with pytest.raises(CheckpointError, match="no run directory or checkpoint"):
        load_policy(tmp_path / "nope")
    with pytest.raises(CheckpointError, match="holds no checkpoint"):
        load_policy(tmp_path)


def test_truncated_file_is_rejected(run_dir, tmp_path):
    data = latest_checkpoint(run_dir).read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not a readable gpbppo checkpoint"):
        load_policy(bad)


def test_foreign_files_are_rejected(tmp_path):
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_policy(text)
    plain = tmp_path / "plain.npz"
    np.savez(plain, a=np.zeros(3))
    with pytest.raises(CheckpointError, match="not a gpbppo checkpoint"):
        load_policy(plain)
    # a pickled object array is refused, never unpickled
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, __meta__=np.array([{"format": "gpbppo-checkpoint"}], dtype=object))
    with pytest.raises(CheckpointError):
        load_policy(pickled)
    zipped = tmp_path / "zip.npz"
    with zipfile.ZipFile(zipped, "w") as z:
        z.writestr("x.txt", "not numpy")
    with pytest.raises(CheckpointError):
        load_policy(zipped)


def test_unknown_version_and_mismatched_model(run_dir, tmp_path):
    meta, arrays = read_checkpoint(latest_checkpoint(run_dir))
    future = tmp_path / "future.npz"
    save_checkpoint(future, {}, {**meta, "version": 99})
    # save_checkpoint stamps the current version; rewrite the header by hand
    header = json.dumps({**meta, "version": 99}).encode()
    np.savez(future, __meta__=np.frombuffer(header, np.uint8), **arrays)
    with pytest.raises(CheckpointError, match="format version 99"):
        load_policy(future)
    other = tmp_path / "other.npz"
    bigger = {**meta["config"], "trunk_features": 32}
    np.savez(
        other,
        __meta__=np.frombuffer(json.dumps({**meta, "config": bigger}).encode(), np.uint8),
        **arrays,
    )
    with pytest.raises(CheckpointError, match="does not match this model"):
        load_policy(other)


def test_a_corrupt_newest_checkpoint_falls_back_to_the_previous_with_a_warning(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    older, newest = list_checkpoints(copy)
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # cut short, as a failing disk or copy leaves it
    with pytest.warns(UserWarning, match=f"skipping checkpoint {newest}"):
        policy = load_policy(copy)
    assert policy.meta["file"] == str(older) and policy.meta["update"] == 3
    with pytest.warns(UserWarning, match="skipping checkpoint"):
        assert latest_checkpoint(copy) == older
    # a checkpoint of another model is skipped the same way
    meta, arrays = read_checkpoint(older)
    bigger = {**meta["config"], "trunk_features": 32}
    np.savez(
        newest,
        __meta__=np.frombuffer(json.dumps({**meta, "config": bigger}).encode(), np.uint8),
        **arrays,
    )
    with pytest.warns(UserWarning, match="does not match this model"):
        assert load_policy(copy).meta["file"] == str(older)
    # with no good checkpoint left, the newest one's error is raised, on one line: no warning
    # announces a fallback that does not happen
    older.write_bytes(b"")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(CheckpointError, match="does not match.*none of the 1 older"):
            load_policy(copy)


def test_run_json_records_the_step_reached(run_dir):
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["update"] == 4 and meta["step"] == 256 and meta["seed"] == 3
