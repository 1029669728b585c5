"""Milestone checkpoints (``train --keep-every``) and the learning curve over them
(``gpbppo eval curve``): which checkpoints are kept, through pruning and resumption, and that
every point of the curve is ``gpbppo evaluate``'s paired fraction on the same episodes."""

import json

import numpy as np
import pytest
from conftest import TINY

from gpbppo.checkpoint import (
    CheckpointError,
    checkpoint_name,
    checkpoint_step,
    list_checkpoints,
    milestone_checkpoints,
    prune_checkpoints,
)
from gpbppo.cli import main
from gpbppo.experiments.curve import learning_curve
from gpbppo.ppo import PPOConfig
from gpbppo.results_io import read_csv
from gpbppo.training import train

# 64 steps an update, a checkpoint every 4 updates: steps 0, 256, ..., 4096
CONFIG = PPOConfig(**TINY)
EVERY = 1000
MILESTONES = [0, 1024, 2048, 3072, 4096]  # the first checkpoint at or past each 1000


def steps_of(run_dir):
    return [checkpoint_step(f) for f in list_checkpoints(run_dir)]


def test_checkpoint_step_reads_the_name_and_refuses_others(tmp_path):
    assert checkpoint_step(tmp_path / checkpoint_name(123_456)) == 123_456
    with pytest.raises(CheckpointError, match="step_<step>.npz"):
        checkpoint_step(tmp_path / "latest.npz")


def test_milestones_are_the_first_checkpoint_past_each_multiple(tmp_path):
    files = [tmp_path / checkpoint_name(s) for s in (0, 300, 600, 999, 1000, 1200, 2500, 4100)]
    kept = [checkpoint_step(f) for f in milestone_checkpoints(files, 1000)]
    # 0 for 0; 1000 for 1000 (999 is short of it); 2500 for 2000; 4100 for both 3000 and 4000
    assert kept == [0, 1000, 2500, 4100]
    assert milestone_checkpoints(files, 0) == []


def test_pruning_as_a_run_goes_keeps_exactly_the_milestones_and_the_newest(tmp_path):
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    rng = np.random.default_rng(0)
    steps = np.cumsum(rng.integers(1, 700, size=60))
    for step in steps:  # written one by one, pruned after each, as the trainer does
        (folder / checkpoint_name(int(step))).write_bytes(b"")
        prune_checkpoints(tmp_path, keep=2, keep_every=EVERY)
    # what survives is what the whole history's milestones and the 2 newest are: pruning
    # never dropped a checkpoint that a later one would have made a milestone
    whole = [folder / checkpoint_name(int(s)) for s in steps]
    expected = {checkpoint_step(f) for f in milestone_checkpoints(whole, EVERY)}
    expected |= {int(s) for s in steps[-2:]}
    assert steps_of(tmp_path) == sorted(expected)
    assert len(expected) < len(steps)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("curve") / "run"
    train(CONFIG, seed=1, out=out, chunk_updates=4, keep=1, keep_every=EVERY, progress=False)
    return out


def test_a_run_keeps_its_milestones_and_records_them(run):
    assert steps_of(run) == MILESTONES
    assert json.loads((run / "run.json").read_text())["keep_every"] == EVERY


def test_a_resumed_run_keeps_the_milestones_run_json_records(run, tmp_path):
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    (resumed / "checkpoints").mkdir()
    (resumed / "run.json").write_bytes((run / "run.json").read_bytes())
    # the run as if killed after its step-2048 checkpoint
    for step in (0, 1024, 2048):
        name = checkpoint_name(step)
        (resumed / "checkpoints" / name).write_bytes((run / "checkpoints" / name).read_bytes())
    train(None, out=resumed, chunk_updates=4, keep=1, resume=True, progress=False)
    assert steps_of(resumed) == MILESTONES
    for step in (3072, 4096):  # retrained: the same checkpoints bit for bit
        name = checkpoint_name(step)
        a, b = (np.load(r / "checkpoints" / name) for r in (run, resumed))
        assert set(a.files) == set(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key])


def test_keep_every_needs_a_run_directory_and_a_non_negative_value(tmp_path):
    with pytest.raises(ValueError, match="run directory"):
        train(CONFIG, keep_every=EVERY, progress=False)
    with pytest.raises(ValueError, match=">= 0"):
        train(CONFIG, out=tmp_path / "bad", keep_every=-1, progress=False)


def test_eval_curve_is_the_evaluated_paired_fraction_at_every_checkpoint(run, tmp_path, capsys):
    out = tmp_path / "curve"
    args = ["eval", "curve", str(run), "--episodes", "6", "--seed", "3", "--out", str(out)]
    assert main([*args, "--preference", "1,0", "--preference", "0.5,0.5"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("step ") == len(MILESTONES)
    rows = read_csv(out / "curve.csv")
    assert [int(r["step"]) for r in rows] == [s for s in MILESTONES for _ in range(2)]
    # the same layouts at every checkpoint: one optimum per preference
    for w in (0, 1):
        assert len({rows[i]["optimum_mean"] for i in range(w, len(rows), 2)}) == 1
    assert (out / "curve.png").stat().st_size > 1000
    summary = json.loads((out / "curve.json").read_text())
    assert [p["step"] for p in summary["by_step"]] == MILESTONES
    # the last point is `gpbppo evaluate`'s figure for the newest checkpoint, same episodes
    assert main(["evaluate", str(run), "--preference", "1,0", "--preference", "0.5,0.5",
                 "--episodes", "6", "--seed", "3", "--json"]) == 0  # fmt: skip
    evaluated = json.loads(capsys.readouterr().out)["results"]
    for row, reference in zip(rows[-2:], evaluated, strict=True):
        assert row["fraction_of_optimum"] == pytest.approx(reference["fraction_of_optimum"])
        assert row["return_mean"] == pytest.approx(reference["return_mean"])


def copy_of(run, tmp_path, steps):
    """The run as it stood with only the checkpoints of ``steps`` on disk."""
    copy = tmp_path / "copy"
    (copy / "checkpoints").mkdir(parents=True, exist_ok=True)
    (copy / "run.json").write_bytes((run / "run.json").read_bytes())
    for file in list_checkpoints(copy):
        file.unlink()
    for step in steps:
        name = checkpoint_name(step)
        (copy / "checkpoints" / name).write_bytes((run / "checkpoints" / name).read_bytes())
    return copy


def test_a_curve_grows_with_its_run_evaluating_only_new_checkpoints(run, tmp_path, monkeypatch):
    """Called again on the same run, the curve evaluates only the checkpoints it lacks and keeps
    the points of those rotated out since: the same rows as one curve over every checkpoint."""
    import gpbppo.experiments.curve as curve

    calls = []
    evaluate = curve.evaluate
    monkeypatch.setattr(
        curve, "evaluate", lambda policy, *a, **k: calls.append(1) or evaluate(policy, *a, **k)
    )
    prefs, out = [[1.0, 0.0], [0.5, 0.5]], tmp_path / "curve"
    curve.learning_curve(copy_of(run, tmp_path, MILESTONES[:3]), out, prefs, 6, 3)
    assert len(calls) == 3
    # the run trained on; its step-0 checkpoint has been deleted since
    grown = curve.learning_curve(copy_of(run, tmp_path, MILESTONES[1:]), out, prefs, 6, 3)
    assert len(calls) == 5  # 3072 and 4096 only
    whole = curve.learning_curve(run, tmp_path / "whole", prefs, 6, 3)
    assert [r["step"] for r in grown] == [s for s in MILESTONES for _ in range(2)]
    # to the last digit: the same checkpoints on the same episodes, the same text
    assert (out / "curve.csv").read_text() == (tmp_path / "whole" / "curve.csv").read_text()
    assert [p["step"] for p in json.loads((out / "curve.json").read_text())["by_step"]] == [
        p["step"] for p in curve.curve_summary(whole)
    ]
    assert grown[0]["preference"] == [1.0, 0.0]  # the kept rows read back as evaluated


def test_a_curve_beside_its_training_run_survives_rotation_and_interruption(
    run, tmp_path, monkeypatch
):
    """While the run trains on, a checkpoint listed when the curve began may be rotated out
    before it is read: it is left out, with a warning naming it. An interrupted curve keeps
    every checkpoint it evaluated (written after each) and, called again, evaluates the rest
    only, to the same curve as one uninterrupted call."""
    import gpbppo.experiments.curve as curve

    evaluate, calls, events = curve.evaluate, [], {}

    def training_beside(policy, *a, **k):
        calls.append(1)
        if len(calls) in events:
            events[len(calls)]()
        return evaluate(policy, *a, **k)

    monkeypatch.setattr(curve, "evaluate", training_beside)
    prefs = [[0.5, 0.5]]
    copy = copy_of(run, tmp_path, MILESTONES)
    newest = copy / "checkpoints" / checkpoint_name(MILESTONES[-1])
    events[1] = newest.unlink  # the run saved on and rotated its newest checkpoint out
    with pytest.warns(UserWarning, match=f"rotated out.*{newest.name}"):
        rows = curve.learning_curve(copy, tmp_path / "rotated", prefs, 4, 3)
    assert [r["step"] for r in rows] == MILESTONES[:-1]

    def interrupt():
        raise KeyboardInterrupt

    calls.clear()
    events.clear()
    events[3] = interrupt  # stopped while evaluating the third checkpoint
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        curve.learning_curve(run, out, prefs, 4, 3)
    assert [int(r["step"]) for r in read_csv(out / "curve.csv")] == MILESTONES[:2]
    events.clear()
    calls.clear()
    curve.learning_curve(run, out, prefs, 4, 3)
    assert len(calls) == len(MILESTONES) - 2
    curve.learning_curve(run, tmp_path / "whole", prefs, 4, 3)
    assert (out / "curve.csv").read_text() == (tmp_path / "whole" / "curve.csv").read_text()


def test_a_curve_of_other_settings_is_refused_not_overwritten(run, tmp_path, capsys):
    out = tmp_path / "curve"
    args = ["eval", "curve", str(run), "--preference", "1,0", "--seed", "3", "--out", str(out)]
    assert main([*args, "--episodes", "4"]) == 0
    before = (out / "curve.csv").read_bytes()
    capsys.readouterr()
    assert main([*args, "--episodes", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings (episodes differ)" in err[0]
    assert (out / "curve.csv").read_bytes() == before
    other = copy_of(run, tmp_path, MILESTONES)
    meta = json.loads((other / "run.json").read_text())
    (other / "run.json").write_text(json.dumps({**meta, "seed": meta["seed"] + 1}))
    with pytest.raises(ValueError, match="run_fingerprint differ"):
        learning_curve(other, out, [[1.0, 0.0]], 4, 3)


def test_eval_curve_refuses_a_checkpoint_file_in_one_line(run, tmp_path, capsys):
    file = list_checkpoints(run)[-1]
    assert main(["eval", "curve", str(file), "--episodes", "2", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a run directory" in err[0]


def test_train_keep_every_on_the_command_line_is_recorded(tmp_path):
    out = tmp_path / "run"
    tiny = ["num_steps=16", "num_minibatches=2", "num_epochs=2", "conv_features=8"]
    tiny += ["trunk_features=16", "head_features=16"]
    argv = ["train", "--preset", "thesis", "--steps", "256", "--num-envs", "4", "--quiet"]
    for item in tiny:
        argv += ["--set", item]
    assert main([*argv, "--keep-every", "1e2", "--out", str(out)]) == 0
    assert json.loads((out / "run.json").read_text())["keep_every"] == 100
    assert steps_of(out) == [0, 256]


def _curve_csv(path, fractions):
    """A curve.csv of one preference: ``{step: fraction}``."""
    from gpbppo.results_io import write_csv

    rows = [
        {
            "step": s,
            "preference": [1.0, 0.0],
            "fraction_of_optimum": f,
            "fraction_of_optimum_se": 0.002,
        }
        for s, f in fractions.items()
    ]
    return write_csv(path / "curve.csv", rows)


def test_the_curve_figure_zooms_on_the_trained_checkpoints_when_the_first_flattens_them(tmp_path):
    """An untrained first checkpoint far below the rest adds a panel of the others on their own
    scale (a wider figure); a curve without one is drawn in one panel."""
    from matplotlib.image import imread

    from gpbppo.plots import plot_curve

    (tmp_path / "low").mkdir()
    (tmp_path / "even").mkdir()
    low = _curve_csv(tmp_path / "low", {0: 0.2, 1000: 0.95, 2000: 0.96, 3000: 0.97})
    even = _curve_csv(tmp_path / "even", {0: 0.93, 1000: 0.95, 2000: 0.96, 3000: 0.97})
    wide = imread(plot_curve(low, tmp_path / "low")).shape[1]
    narrow = imread(plot_curve(even, tmp_path / "even")).shape[1]
    assert wide > 1.4 * narrow


def test_a_curve_averaged_over_the_symmetries_is_another_curve(run, tmp_path, capsys):
    """``--symmetry``: every checkpoint is evaluated averaged over the grid's symmetries, on the
    same layouts; its settings differ from the plain curve's (so one is not resumed as the
    other), while a curve.json of before the setting existed reads as the plain network's."""
    out = tmp_path / "curve"
    args = ["eval", "curve", str(run), "--preference", "0.5,0.5", "--episodes", "6"]
    assert main([*args, "--out", str(out)]) == 0
    plain = read_csv(out / "curve.csv")
    summary = json.loads((out / "curve.json").read_text())
    assert summary["symmetry"] == "none"
    del summary["symmetry"]  # as an older curve wrote it: resumed, nothing evaluated again
    (out / "curve.json").write_text(json.dumps(summary))
    assert main([*args, "--out", str(out)]) == 0
    assert read_csv(out / "curve.csv") == plain
    capsys.readouterr()
    assert main([*args, "--out", str(out), "--symmetry", "dihedral"]) == 2
    assert "symmetry differ" in capsys.readouterr().err
    averaged_out = tmp_path / "averaged"
    assert main([*args, "--out", str(averaged_out), "--symmetry", "dihedral"]) == 0
    averaged = read_csv(averaged_out / "curve.csv")
    assert json.loads((averaged_out / "curve.json").read_text())["symmetry"] == "dihedral"
    assert [r["optimum_mean"] for r in averaged] == [r["optimum_mean"] for r in plain]
    assert [r["return_mean"] for r in averaged] != [r["return_mean"] for r in plain]


def test_a_rollout_improvement_curve_matches_evaluate_and_is_never_below_greedy(
    run, tmp_path, capsys
):
    """``--rollout-improvement``: every checkpoint plays its greedy policy improved by one step
    of rollout on the same layouts, so no point of the curve is below the greedy curve's; its
    last point is ``gpbppo evaluate --rollout-improvement``'s figure, and it is another curve
    than the greedy one (refused in the same ``--out``)."""
    args = ["eval", "curve", str(run), "--preference", "0.5,0.5", "--episodes", "3", "--greedy"]
    greedy_out, improved_out = tmp_path / "greedy", tmp_path / "improved"
    assert main([*args, "--out", str(greedy_out)]) == 0
    assert main([*args, "--out", str(improved_out), "--rollout-improvement"]) == 0
    greedy, improved = read_csv(greedy_out / "curve.csv"), read_csv(improved_out / "curve.csv")
    assert json.loads((improved_out / "curve.json").read_text())["rollout_improvement"] is True
    assert [r["optimum_mean"] for r in improved] == [r["optimum_mean"] for r in greedy]
    gains = [b["return_mean"] - a["return_mean"] for a, b in zip(greedy, improved, strict=True)]
    assert min(gains) >= -1e-6 and max(gains) > 1e-3
    capsys.readouterr()
    assert main([*args, "--out", str(greedy_out), "--rollout-improvement"]) == 2
    assert "rollout_improvement differ" in capsys.readouterr().err
    assert main(["evaluate", str(run), "--preference", "0.5,0.5", "--episodes", "3",
                 "--rollout-improvement", "--json"]) == 0  # fmt: skip
    evaluated = json.loads(capsys.readouterr().out)["results"][0]
    assert improved[-1]["return_mean"] == pytest.approx(evaluated["return_mean"])
