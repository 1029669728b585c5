"""benchmarks/mujoco_study.py's report: ours beside MORL-Baselines' anchors for the same id,
the figures over seeds, and the machine and load each run trained on (or that it was not
recorded, for a run trained by an earlier invocation that did not record it)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import mujoco_study  # noqa: E402

from gpbppo.ppo import PPOConfig  # noqa: E402


def row(seed: int, hv: float, eum: float, train_s: float, machine: str | None) -> dict:
    config = PPOConfig.from_preset("mujoco", env_id="mo-hopper-2d-v4").to_dict()
    result = {
        "env_id": "mo-hopper-2d-v4",
        "seed": seed,
        "steps": config["total_steps"],
        "train_s": train_s,
        "eval_s": 1.0,
        "metrics": {"eval/hypervolume": hv, "eval/eum": eum, "eval/cardinality": 3},
        "front": [],
        "config": config,
    }
    if machine is not None:
        result["machine"] = machine
    return result


def test_report_puts_ours_beside_the_anchors_and_names_the_machine():
    rows = [
        row(0, 100_000.0, 200.0, 240.0, "a machine; load average 1.00 1.00 1.00"),
        row(1, 120_000.0, 220.0, 360.0, None),
    ]
    report = mujoco_study.report(rows, "python benchmarks/mujoco_study.py")
    ours = next(line for line in report.splitlines() if "GPB PPO (ours)" in line)
    cells = [cell.strip() for cell in ours.split("|")[1:-1]]
    assert cells[:4] == ["mo-hopper-2d-v4", "GPB PPO (ours)", "2", "1,000,000"]
    assert cells[4] == "110,000.0 ± 14,142.1"  # mean ± std over the seeds (ddof 1)
    assert cells[5] == "210.0 ± 14.1"
    assert cells[6] == "5.0 ± 1.4"  # training minutes
    # HV per hour of training: 100k / (4 / 60) and 120k / (6 / 60)
    assert cells[7] == "1,350,000.0 ± 212,132.0"
    assert "GPI-PD (anchor)" in report and "CAPQL (anchor)" in report
    assert "a machine; load average 1.00 1.00 1.00" in report and "not recorded" in report


def test_machine_line_names_the_cpu_and_the_load():
    line = mujoco_study.machine_line()
    assert "CPU cores" in line and "load average" in line
