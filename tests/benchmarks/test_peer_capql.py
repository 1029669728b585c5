"""benchmarks/peer_capql.py end to end on a tiny budget: MORL-Baselines' CAPQL trains (some
gradient steps), is evaluated under the MuJoCo study's protocol, and results.json / report.md
are written into --out and nowhere else."""

import json
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("mujoco")
pytest.importorskip("mo_gymnasium")
pytest.importorskip("morl_baselines.multi_policy.capql.capql")

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import peer_capql  # noqa: E402

ROW_KEYS = {
    "env_id",
    "algorithm",
    "seed",
    "steps",
    "gradient_steps",
    "train_s",
    "eval_s",
    "weights",
    "episodes",
    "metrics",
    "front",
    "config",
}


def test_tiny_run_writes_finite_metrics(tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # anything written outside --out would land here
    out = tmp_path / "out"
    argv = ["--out", str(out), "--envs", "mo-hopper-2d-v4", "--seeds", "1", "--steps", "300"]
    argv += ["--learning-starts", "290", "--weights", "3", "--episodes", "1"]
    argv += ["--max-episode-steps", "100"]
    assert peer_capql.main(argv) == 0

    assert sorted(p.name for p in out.iterdir()) == ["report.md", "results.json"]
    assert list(cwd.iterdir()) == []
    (row,) = json.loads((out / "results.json").read_text())
    assert set(row) >= ROW_KEYS
    assert row["env_id"] == "mo-hopper-2d-v4" and row["algorithm"] == "CAPQL"
    assert row["steps"] == 300 and row["gradient_steps"] == 11
    assert row["train_s"] > 0 and row["eval_s"] > 0
    for key in ("eval/hypervolume", "eval/eum", "eval/cardinality"):
        assert math.isfinite(row["metrics"][key])
    assert len(row["front"]) == 3
    config = row["config"]
    assert config["gamma"] == 0.99 and config["learning_starts"] == 290
    assert config["batch_size"] == 128  # MORL-Baselines' default, untouched
    report = (out / "report.md").read_text()
    assert "CAPQL (this machine)" in report and "Not the protocol" in report
    assert "CAPQL (anchor)" in report  # mo-hopper-2d-v4 has MORL-Baselines' anchor
    assert "load average" in report  # a wall-clock figure names the machine's load
