"""TensorBoard and (offline) W&B logging, with the metric names MORL users know."""

import json

import numpy as np
import pytest
from conftest import TINY

from gpbppo.evaluation.mo import training_evaluation
from gpbppo.ppo import PPOConfig
from gpbppo.tracking import make_trackers, scalars
from gpbppo.training import train


def test_scalars_split_vectors_and_skip_counters():
    row = {
        "update": 3,
        "step": 96,
        "charts/episodic_return": 1.5,
        "charts/objective_rewards": [1, 2],
    }
    assert scalars(row) == {
        "charts/episodic_return": 1.5,
        "charts/objective_rewards/0": 1.0,
        "charts/objective_rewards/1": 2.0,
    }


def _tensorboard_scalars(logdir) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(logdir))
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }


def test_training_logs_to_tensorboard_with_in_training_evaluation(tmp_path):
    pytest.importorskip("tensorboardX")
    pytest.importorskip("tensorboard")
    config = PPOConfig(**TINY)  # 64 updates of 64 steps
    out = tmp_path / "run"
    trackers = make_trackers(["tensorboard"], out, config.to_dict(), "run")
    train(
        config,
        out=out,
        chunk_updates=16,
        progress=False,
        trackers=trackers,
        eval_every=32,
        evaluate=training_evaluation(4, 2),  # 4 equally spaced preferences, 2 episodes each
    )
    for tracker in trackers:
        tracker.close()
    logged = _tensorboard_scalars(out / "tensorboard")
    names = ("charts/episodic_return", "losses/policy_loss", "charts/objective_rewards/1")
    cleanrl = ("charts/episodic_length", "losses/old_approx_kl", "losses/explained_variance")
    for name in (*names, *cleanrl):  # every name the trainer gives is passed through
        assert [step for step, _ in logged[name]] == [64 * u for u in range(1, 65)]
    # evaluated at updates 32 and 64, with the same values as the metrics file
    assert [step for step, _ in logged["eval/hypervolume"]] == [64 * 32, 64 * 64]
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    evaluated = [row for row in rows if "eval/hypervolume" in row]
    assert [row["update"] for row in evaluated] == [32, 64]
    np.testing.assert_allclose(
        [v for _, v in logged["eval/eum"]], [row["eval/eum"] for row in evaluated], rtol=1e-6
    )
    assert all(row["eval/hypervolume"] >= 0 for row in evaluated)


def test_wandb_runs_offline_by_default(tmp_path, monkeypatch):
    wandb = pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    (tracker,) = make_trackers(["wandb"], tmp_path, {"lr": 1e-3}, "test-run")
    assert tracker.run.settings.mode == "offline"
    tracker.log({"update": 1, "step": 64, "charts/episodic_return": 2.5}, 64)
    tracker.log({"update": 2, "step": 128, "eval/hypervolume": 3.0, "eval/eum": 1.0}, 128)
    tracker.close()
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and list(runs[0].glob("*.wandb"))
    assert wandb.run is None  # finished


def test_unknown_tracker_and_mode_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown tracker 'mlflow'"):
        make_trackers(["mlflow"], tmp_path, {}, "x")
    pytest.importorskip("wandb")
    with pytest.raises(ValueError, match="wandb mode must be one of"):
        make_trackers(["wandb"], tmp_path, {}, "x", wandb_mode="cloud")


def test_in_training_evaluation_is_passed_in_not_implied():
    """The training loop imports no evaluation code: a period without a function is refused."""
    with pytest.raises(ValueError, match="needs an evaluate function"):
        train(PPOConfig(**TINY), eval_every=8, progress=False)
