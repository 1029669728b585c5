"""``reproduce`` end to end on a micro budget: every model, every protocol, the report, and
resumption (a rerun redoes nothing)."""

import time

import pytest

from gpbppo.cli import main
from gpbppo.experiments.reproduce import Budget, reproduce

MICRO = Budget(
    gpb_steps=1024,
    ppo_steps=512,
    learning_rate=1e-3,
    front_episodes=2,
    compare_episodes=10,
    shift_episodes=4,
)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    report = reproduce("exp1", out, MICRO, progress=False, log=lambda *_: None)
    return out, report


def test_report_has_every_table_and_figure(study):
    out, report = study
    text = report.read_text()
    for heading in (
        "GPB PPO vs standard PPO",
        "front over the 0.01 grid",
        "Sampling granularity",
        "Time-dependent",
        "Region-dependent",
    ):
        assert heading in text
    assert "| [0.5,0.5] | 5.40 | 5.55 |" in text  # the thesis beside ours
    assert "GPB / optimum" in text  # each method against the optimum of its own episodes
    for name in ("front.png", "compare.png", "granularity.png", "time_shift_P6.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    assert len(list((out / "models").glob("ppo-*"))) == 10
    assert len(list((out / "models").glob("gpb-*"))) == 3


def test_rerun_resumes_without_redoing_work(study):
    out, _ = study
    logs = []
    start = time.perf_counter()
    reproduce("exp1", out, MICRO, progress=False, log=logs.append)
    assert not any("train" in line for line in logs), logs
    assert sum("skipped" in line for line in logs) == 5
    assert time.perf_counter() - start < 120


def test_reproduce_cli_rejects_unknown_experiment(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "exp3", "--out", "x"])
