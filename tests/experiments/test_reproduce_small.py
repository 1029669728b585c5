"""The thesis' first experiment at the "small" budget (about 15 minutes on 2 CPU cores): every
model trained, every protocol run, and the learned policies far above a random one (~0.6 at
every preference). Marked ``slow``: run with ``pytest -m slow``."""

import numpy as np
import pytest

from gpbppo.experiments.reproduce import reproduce
from gpbppo.results_io import read_csv

pytestmark = pytest.mark.slow


def test_small_exp1_reproduction_learns(tmp_path):
    report = reproduce("exp1", tmp_path, "small", progress=False, log=lambda *_: None)
    assert "GPB PPO vs standard PPO" in report.read_text()
    rows = read_csv(tmp_path / "results" / "compare.csv")
    by_method = {
        method: np.array([float(r["return_mean"]) for r in rows if r["method"] == method])
        for method in ("gpb", "ppo")
    }
    assert len(by_method["gpb"]) == len(by_method["ppo"]) == 10
    # 250k GPB steps (60k per standard-PPO model) at learning rate 1e-3: random is ~0.6
    assert by_method["gpb"].min() > 1.0, by_method["gpb"]  # measured 1.16-1.24
    assert by_method["ppo"].mean() > 0.75, by_method["ppo"]  # measured 0.81-0.93
    front = read_csv(tmp_path / "results" / "front.csv")
    assert len(front) == 101
