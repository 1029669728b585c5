"""``gpbppo sweep-report``: the arms' intervals over seeds, the off-preference items, the
comparison with a baseline, and the commands, from sweep files written by hand."""

import numpy as np
import pytest
from scipy import stats

from gpbppo.cli import main
from gpbppo.cli.fields import parse_overrides
from gpbppo.cli.scale import parse_grid
from gpbppo.results_io import read_csv, write_csv, write_json
from gpbppo.scale.sweep_report import load_arms, summarize, sweep_command, write_sweep_report

PREFERENCES = [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
LABELS = ["[1,0]", "[0.5,0.5]", "[0,1]"]


def _write_sweep(folder, arms: dict[str, list[tuple[float, float, float]]], items=None):
    """A finished sweep of ``arms``: per point, per seed, the fractions at the 3 preferences;
    items ``(point, seed) -> [(a, b)] * 3`` (default 5/1, 3/3, 1/5)."""
    rows = []
    for point, seeds in arms.items():
        for seed, fractions in enumerate(seeds):
            row = {"point": point, "seed": seed, "mean_return": 1.0, "fraction_of_ceiling": 0.9}
            row["mean_fraction"], row["min_fraction"] = float(np.mean(fractions)), min(fractions)
            given = (items or {}).get((point, seed), [(5, 1), (3, 3), (1, 5)])
            for label, fraction, (a, b) in zip(LABELS, fractions, given, strict=True):
                row[f"fraction@{label}"] = fraction
                row[f"items@{label}"] = f"{a:.2f}/{b:.2f}"
            rows.append(row | {"run": f"{folder}/runs/{point}-seed{seed}/run"})
    folder.mkdir(parents=True)
    write_csv(folder / "sweep.csv", rows)
    write_json(
        folder / "sweep.json",
        {
            "env_id": "gather-2obj",
            "steps": 1000000,
            "grid": {"preference_input": [p.split("=")[1] for p in arms]},
            "seeds": list(range(3)),
            "base": {"learning_rate": 0.001, "observe_time": True, "conv_features": [8, 8]},
            "preset": "thesis",
            "episodes": 1000,
            "preferences": PREFERENCES,
            "backend": "local",
            "failed": {},
        },
    )
    return folder


ARMS = {
    "preference_input=planes": [(0.90, 0.95, 0.91), (0.92, 0.96, 0.90), (0.88, 0.94, 0.89)],
    "preference_input=film": [(0.97, 0.98, 0.97), (0.98, 0.99, 0.96), (0.99, 0.98, 0.98)],
}


def test_an_arms_figures_are_its_seeds_mean_and_t_interval(tmp_path):
    items = {("preference_input=film", s): [(6, 0.5 + s), (3, 3), (0.2, 6)] for s in range(3)}
    arms, _ = load_arms([_write_sweep(tmp_path / "s", ARMS, items)])
    film = summarize(next(a for a in arms if a["arm"] == "preference_input=film"))
    at_10 = np.array([0.97, 0.98, 0.99])
    assert film["seeds"] == 3
    assert film["fraction@[1,0]"] == pytest.approx(at_10.mean())
    half = stats.t.ppf(0.975, 2) * at_10.std(ddof=1) / np.sqrt(3)
    assert film["fraction@[1,0]_ci"] == pytest.approx(half)
    worst = np.array([min(f) for f in ARMS["preference_input=film"]])
    assert film["min_fraction"] == pytest.approx(worst.mean())
    # off-preference items: objective 2 at [1,0], objective 1 at [0,1]; none at [0.5,0.5]
    assert film["off_items@[1,0]"] == pytest.approx(1.5)  # 0.5, 1.5, 2.5
    assert film["off_items@[0,1]"] == pytest.approx(0.2)
    assert "off_items@[0.5,0.5]" not in film
    assert film["items@[1,0]"] == pytest.approx([6, 1.5])


def test_the_report_compares_each_arm_with_the_baseline_by_welch(tmp_path):
    out = tmp_path / "report"
    path = write_sweep_report(
        [_write_sweep(tmp_path / "s", ARMS)], out, title="T", baseline="preference_input=planes"
    )
    text = path.read_text()
    a = np.array([np.mean(f) for f in ARMS["preference_input=film"]])
    b = np.array([np.mean(f) for f in ARMS["preference_input=planes"]])
    test = stats.ttest_ind(a, b, equal_var=False)
    low, high = test.confidence_interval(0.95)
    film = "| `preference_input=film` | `preference_input=planes` | mean"
    line = next(ln for ln in text.splitlines() if ln.startswith(film))
    assert f"{100 * (a.mean() - b.mean()):+.1f}" in line
    assert f"[{100 * low:+.1f}, {100 * high:+.1f}]" in line
    assert "| `preference_input=planes` | 3 |" in text  # the table's row of the baseline
    assert (out / "figures" / "fraction_by_preference.png").stat().st_size > 1000
    rows = read_csv(out / "arms.csv")
    assert [r["arm"] for r in rows] == list(ARMS) and rows[1]["seeds"] == 3


def test_each_note_is_a_paragraph_under_the_title(tmp_path):
    path = write_sweep_report(
        [_write_sweep(tmp_path / "s", ARMS)], tmp_path / "r", title="T", notes=["one.", "two."]
    )
    assert path.read_text().startswith("# T\n\none.\n\ntwo.\n\n")


def test_versus_compares_an_arm_with_its_own_baseline(tmp_path, capsys):
    """``--versus ARM BASELINE``: an arm that changes one thing of another arm is compared
    with that arm, the rest with ``--baseline``; each row names its baseline, Holm adjusts
    over all the comparisons, and the report's command lists the pair."""
    arms = {**ARMS, "preference_input=weighted": [(0.99, 0.99, 0.98)] * 2 + [(1.0, 0.99, 0.99)]}
    _write_sweep(tmp_path / "s", arms)
    out = tmp_path / "r"
    args = ["sweep-report", str(tmp_path / "s"), "--out", str(out)]
    args += ["--baseline", "preference_input=planes"]
    args += ["--versus", "preference_input=weighted", "preference_input=film"]
    assert main(args) == 0
    capsys.readouterr()
    text = (out / "report.md").read_text()
    assert "## Each arm against its baseline" in text
    film_vs = "| `preference_input=film` | `preference_input=planes` | mean |"
    weighted_vs = "| `preference_input=weighted` | `preference_input=film` | mean |"
    assert film_vs in text and weighted_vs in text
    line = next(ln for ln in text.splitlines() if ln.startswith(weighted_vs))
    a = np.array([np.mean(f) for f in arms["preference_input=weighted"]])
    b = np.array([np.mean(f) for f in ARMS["preference_input=film"]])
    assert f"{100 * (a.mean() - b.mean()):+.1f}" in line  # against film, not planes
    assert "--versus preference_input=weighted preference_input=film" in text
    bad = [*args[:3], str(tmp_path / "r2"), "--versus", "preference_input=film", "nope"]
    assert main(bad) != 0
    assert "baseline 'nope' is not an arm" in capsys.readouterr().err


def test_the_written_command_reads_back_as_the_sweep(tmp_path):
    _write_sweep(tmp_path / "s", ARMS)
    (arms, sweeps) = load_arms([tmp_path / "s"])
    command = sweep_command(sweeps[0]).split()
    assert command[:2] == ["gpbppo", "sweep"]
    sets = [command[i + 1] for i, c in enumerate(command) if c == "--set"]
    grids = [command[i + 1] for i, c in enumerate(command) if c == "--grid"]
    assert parse_overrides(sets) == {
        "learning_rate": 0.001,
        "observe_time": True,
        "conv_features": (8, 8),
    }
    assert parse_grid(grids) == {"preference_input": ["planes", "film"]}
    assert command[command.index("--steps") + 1] == "1e6"
    assert " ".join(command).count("--preference ") == 3


def test_several_sweeps_name_their_arms_by_folder(tmp_path):
    one = _write_sweep(tmp_path / "input", ARMS)
    two = _write_sweep(
        tmp_path / "lr", {"preference_input=planes": ARMS["preference_input=planes"]}
    )
    arms, sweeps = load_arms([one, two])
    assert [a["arm"] for a in arms] == [
        "input/preference_input=planes",
        "input/preference_input=film",
        "lr/preference_input=planes",
    ]
    assert len(sweeps) == 2


def test_bad_input_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["sweep-report", str(tmp_path / "empty"), "--out", str(tmp_path / "r")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a finished sweep" in err[0]
    _write_sweep(tmp_path / "s", ARMS)
    assert (
        main(["sweep-report", str(tmp_path / "s"), "--out", str(tmp_path / "r"), "--baseline", "x"])
        != 0
    )
    assert "baseline 'x' is not an arm" in capsys.readouterr().err
