"""The command line: train / evaluate / play end to end, and one-line errors on bad input."""

import json
import subprocess
import sys

import pytest

from gpbppo.cli import main


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "gpbppo.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    result = run_cli("train", "--steps", "1024", "--seed", "1", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "training GPB PPO on gather-2obj" in result.stdout
    return out


def test_quickstart_trains_the_project_preset_and_prints_the_paired_optimum(tmp_path, capsys):
    """The README's first command, at a budget a test affords: it trains the ``aligned``
    preset, then prints and writes the return at the thesis' 10 preferences beside the exact
    optimum of the same episodes."""
    out = tmp_path / "q"
    argv = ["quickstart", "--steps", "1024", "--num-envs", "4", "--episodes", "6"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "preset aligned" in printed and "of the optimum of the same episodes" in printed
    config = json.loads((out / "run.json").read_text())["config"]
    assert (config["preset"], config["egocentric"], config["total_steps"]) == (
        "aligned",
        True,
        1024,
    )
    rows = json.loads((out / "quickstart.json").read_text())
    assert len(rows) == 10 and rows[0]["preference"] == [1.0, 0.0]
    for row in rows:
        # the paired optimum of 6 layouts: at least one item per episode (items are never
        # fewer than 6 per objective) and at most the preference's best item count
        assert 1 <= row["optimum_mean"] <= 6 + 1e-6
        assert 0 <= row["return_mean"] <= row["optimum_mean"] + 1e-6
        # the ratio of the means over the same episodes (evaluation.paired.paired_fraction)
        assert row["fraction_of_optimum"] == pytest.approx(
            row["return_mean"] / row["optimum_mean"], rel=1e-6
        )
    # another seed into the same directory is refused in one line, unless --force
    assert main([*argv, "--seed", "1", "--out", str(out), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*argv, "--seed", "1", "--out", str(out), "--quiet", "--force"]) == 0
    assert json.loads((out / "run.json").read_text())["seed"] == 1


def test_train_standard_ppo_and_evaluate_json(trained, tmp_path):
    out = tmp_path / "ppo"
    result = run_cli(
        "train", "--steps", "512", "--preference", "0.7,0.3", "--out", str(out), "--quiet"
    )
    assert result.returncode == 0, result.stderr
    assert "standard PPO at [0.7,0.3]" in result.stdout
    result = run_cli(
        "evaluate",
        str(out),
        "--preference",
        "0.7,0.3",
        "--preference",
        "1,0",
        "--episodes",
        "20",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [r["preference"] for r in report["results"]] == [[0.7, 0.3], [1.0, 0.0]]
    row = report["results"][0]
    assert row["episodes"] == 20 and len(row["objective_means"]) == 2
    assert row["ceiling"] == 5.71 and 0 <= row["return_mean"] <= 6


def test_evaluate_table_defaults_to_selected_preferences(trained):
    result = run_cli("evaluate", str(trained), "--episodes", "10")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    # title, header, 10 rows, what the items up to the last item of value are
    assert "[0.53,0.47]" in result.stdout and len(lines) == 13
    assert "the exact optimum of these same episodes" in lines[0]
    assert "optimum" in lines[1] and "% optimum" in lines[1] and "ceiling" not in lines[1]
    assert "optimal eps" in lines[1] and "to last of value" in lines[1]
    assert lines[-1].startswith("to last of value: ")


def test_evaluate_json_pairs_the_episodes_with_their_optimum(trained, capsys):
    prefs = ["--preference", "0.7,0.3", "--preference", "1,0", "--episodes", "20"]
    assert main(["evaluate", str(trained), *prefs, "--seed", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["results"]
    for row in rows:
        assert 0 < row["optimum_mean"] <= 6 and row["optimum_std"] >= 0
        assert row["fraction_of_optimum"] <= 1 + 1e-6
        assert row["fraction_of_optimum"] == pytest.approx(row["return_mean"] / row["optimum_mean"])
        assert row["fraction_of_optimum_se"] >= 0
        assert row["items_mean"] == pytest.approx(row["objective_means"])
        assert all(
            0 <= a <= b + 1e-6
            for a, b in zip(row["items_to_last_gain_mean"], row["items_mean"], strict=True)
        )
        assert 0 <= row["optimal_share"] <= 1
        assert len(row["optimum_items_mean"]) == 2
    # `gpbppo optimum` at the same preferences, episodes and seed: the same layouts
    assert main(["optimum", "--env", "gather-2obj", *prefs, "--seed", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["horizon"] == 25 and report["seconds"] >= 0
    for row, alone in zip(rows, report["results"], strict=True):
        assert alone["preference"] == row["preference"]
        assert alone["optimum_mean"] == pytest.approx(row["optimum_mean"], abs=1e-9)
        assert alone["optimum_items_mean"] == pytest.approx(row["optimum_items_mean"])


def test_evaluate_averages_a_run_over_the_grids_symmetries(trained, capsys, tmp_path):
    """``--symmetry dihedral``: the run's parameters in the network averaged over the square's
    eight symmetries, played on the same layouts; a vector environment's run is refused."""
    prefs = ["--preference", "0.7,0.3", "--preference", "1,0", "--episodes", "20", "--json"]
    assert main(["evaluate", str(trained), *prefs]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(trained), *prefs, "--symmetry", "dihedral"]) == 0
    averaged = json.loads(capsys.readouterr().out)
    assert (plain["symmetry"], averaged["symmetry"]) == ("none", "dihedral")
    table = ["evaluate", str(trained), "--episodes", "4"]
    assert main([*table, "--symmetry", "dihedral"]) == 0
    assert "averaged over the grid's symmetries (dihedral)" in capsys.readouterr().out
    assert main([*table, "--symmetry", "none"]) == 0  # as trained: nothing averaged to say
    assert "averaged" not in capsys.readouterr().out.splitlines()[0]
    pairs = list(zip(plain["results"], averaged["results"], strict=True))
    assert all(a["optimum_mean"] == b["optimum_mean"] for a, b in pairs)  # the same layouts
    assert any(a["return_mean"] != b["return_mean"] for a, b in pairs)  # another policy
    # the protocols take it too, and record it
    out = tmp_path / "compare"
    argv = ["eval", "compare", str(trained), "--episodes", "4", "--out", str(out)]
    assert main([*argv, "--symmetry", "flips"]) == 0
    assert json.loads((out / "compare.json").read_text())["symmetry"] == "flips"


def test_evaluate_against_the_thesis_objectives_optimum(tmp_path, capsys):
    """``--discounted-optimum``: the thesis' objective's optimum on the same episodes, which
    ``gpbppo optimum --discounted`` at the run's gamma gives alone; a run that observed time
    is refused (it learned another objective)."""
    trained = tmp_path / "thesis"
    assert main(["train", "--preset", "thesis", "--steps", "512", "--out", str(trained)]) == 0
    capsys.readouterr()
    prefs = ["--preference", "0.7,0.3", "--preference", "1,0", "--episodes", "12"]
    assert main(["evaluate", str(trained), *prefs, "--discounted-optimum", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["results"]
    for row in rows:
        own = row["discounted_optimum_mean"]
        assert 0 < own <= row["optimum_mean"] + 1e-9
        assert row["discounted_optimum_fraction"] == pytest.approx(own / row["optimum_mean"])
        assert row["fraction_of_discounted_optimum"] == pytest.approx(row["return_mean"] / own)
        assert row["fraction_of_discounted_optimum_se"] >= 0
    args = ["optimum", *prefs, "--discounted", "0.995", "--json"]  # the run's gamma (thesis)
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["discounted_gamma"] == 0.995
    for row, alone in zip(rows, report["results"], strict=True):
        assert alone["discounted_optimum_mean"] == pytest.approx(row["discounted_optimum_mean"])
        assert alone["discounted_optimum_fraction_se"] >= 0
    assert main(["evaluate", str(trained), *prefs, "--discounted-optimum"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "cap %" in lines[1] and "% of cap" in lines[1] and lines[-1].startswith("cap:")
    assert main(["optimum", *prefs, "--discounted", "0.995"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "thesis objective" in lines[1] and lines[-2].startswith("thesis objective:")


def test_discounted_optimum_of_a_run_that_observed_time_is_its_own_objectives(trained, capsys):
    """A run that observes time learned the discounted return within the horizon: its cap is
    that objective's (``gpbppo optimum --discounted GAMMA --horizon-terminal`` alone), not the
    thesis' infinite-horizon one."""
    # the default preset on the grids (aligned) observes time
    assert json.loads((trained / "run.json").read_text())["config"]["observe_time"] is True
    prefs = ["--preference", "0.9,0.1", "--episodes", "30"]
    assert main(["evaluate", str(trained), *prefs, "--discounted-optimum", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["results"]
    assert row["discounted_horizon_terminal"] is True and row["discounted_gamma"] == 0.995
    assert main(["optimum", *prefs, "--discounted", "0.995", "--horizon-terminal", "--json"]) == 0
    (own,) = json.loads(capsys.readouterr().out)["results"]
    assert own["discounted_optimum_mean"] == pytest.approx(row["discounted_optimum_mean"])
    assert main(["optimum", *prefs, "--discounted", "0.995", "--json"]) == 0
    (thesis,) = json.loads(capsys.readouterr().out)["results"]
    # the thesis' objective gives up several % at [0.9,0.1] (docs/spec.md §5.4), its own less
    assert thesis["discounted_optimum_mean"] < own["discounted_optimum_mean"]
    assert own["discounted_optimum_mean"] <= own["optimum_mean"] + 1e-9
    assert main(["evaluate", str(trained), *prefs, "--discounted-optimum"]) == 0
    assert (
        "own objective (the return discounted at 0.995, counted within the horizon"
        in (capsys.readouterr().out.splitlines()[-1])
    )
    assert main(["optimum", *prefs, "--horizon-terminal"]) == 2
    assert "give both" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:
        main(["optimum", "--discounted", "1"])
    assert refused.value.code == 2
    assert "expected a number in (0, 1)" in capsys.readouterr().err


def test_evaluate_with_rollout_improvement_never_returns_less_than_greedy(trained, capsys):
    """``--rollout-improvement``: the greedy policy improved by one step of rollout plays the
    same layouts as ``--greedy`` and no episode returns less, so neither does the mean; the
    JSON and the table's title say how the episodes were played."""
    prefs = ["--preference", "0.7,0.3", "--episodes", "8"]
    assert main(["evaluate", str(trained), *prefs, "--greedy", "--json"]) == 0
    greedy = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(trained), *prefs, "--rollout-improvement", "--json"]) == 0
    improved = json.loads(capsys.readouterr().out)
    assert greedy["rollout_improvement"] is False and improved["rollout_improvement"] is True
    (g,), (r,) = greedy["results"], improved["results"]
    assert r["optimum_mean"] == g["optimum_mean"]  # the same layouts
    assert r["return_mean"] >= g["return_mean"] - 1e-6
    assert r["fraction_of_optimum"] <= 1 + 1e-6
    assert main(["evaluate", str(trained), *prefs, "--rollout-improvement"]) == 0
    assert "played by rollout improvement" in capsys.readouterr().out.splitlines()[0]


def test_optimum_table_and_its_errors(capsys):
    args = ["optimum", "--preference", "0.5,0.5", "--preference", "0,1", "--episodes", "10"]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "gather-2obj-v0: the exact optimum" in lines[0] and "seconds" in lines[1]
    assert [line.split()[0] for line in lines[2:4]] == ["[0.5,0.5]", "[0,1]"]
    assert len(lines) == 5 and lines[4].startswith("computed in")
    assert main(["optimum", "--env", "gather-3obj", "--episodes", "2"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2 + 8 + 1  # its 8 selected preferences
    for bad, message in [
        (["--preference", "0.5,0.6"], "sums to 1.1"),
        (["--preference", "0.2,0.3,0.5"], "has 3 entries"),
        (["--env", "deep-sea-treasure-v0"], "defined for the gathering grids"),
        (["--env", "gather-9obj"], "unknown environment id 'gather-9obj'"),
    ]:
        assert main(["optimum", *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_play_prints_frames_and_saves_gif(trained, tmp_path):
    gif = tmp_path / "episode.gif"
    result = run_cli("play", str(trained), "--preference", "0.5,0.5", "--gif", str(gif))
    assert result.returncode == 0, result.stderr
    assert "t=25" in result.stdout and "return" in result.stdout
    from PIL import Image

    with Image.open(gif) as image:
        assert image.size == (256, 256) and image.n_frames > 1
        durations = []
        for i in range(image.n_frames):  # identical consecutive frames are merged
            image.seek(i)
            durations.append(image.info["duration"])
    assert sum(durations) == 26 * 250


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--env", "gather-9obj", "--out", "x"], "unknown environment id 'gather-9obj'"),
        (["train", "--preference", "0.5,0.6", "--out", "x"], "sums to 1.1"),
        (["train", "--preference", "0.2,0.3,0.5", "--out", "x"], "has 3 entries"),
        (["train", "--preference", "a,b", "--out", "x"], "comma-separated"),
        (["evaluate", "does/not/exist"], "no run directory or checkpoint"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_preference_for_a_run_and_corrupt_checkpoint(trained, tmp_path, capsys):
    assert main(["evaluate", str(trained), "--preference", "0.2,0.3,0.5"]) == 2
    assert "has 3 entries but the environment has 2 objectives" in capsys.readouterr().err
    corrupt = tmp_path / "bad.npz"
    corrupt.write_bytes(b"\x00" * 100)
    assert main(["play", str(corrupt), "--preference", "1,0"]) == 2
    assert "not a readable gpbppo checkpoint" in capsys.readouterr().err


def test_bad_flag_values_are_argparse_errors():
    result = run_cli("train", "--steps", "-5", "--out", "x")
    assert result.returncode == 2 and "expected a positive integer" in result.stderr
    assert "Traceback" not in result.stderr


def test_eval_front_and_region_shift_commands(trained, tmp_path, capsys):
    assert main(["eval", "front", str(trained), "--episodes", "2", "--out", str(tmp_path)]) == 0
    assert "hypervolume" in capsys.readouterr().out
    assert (tmp_path / "front.csv").is_file() and (tmp_path / "front.json").is_file()
    args = [
        "eval",
        "region-shift",
        str(trained),
        "--lookahead",
        "1",
        "5",
        "--episodes",
        "4",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "L=1" in out and "L=5" in out and (tmp_path / "region_shift.csv").is_file()


def test_eval_compare_prints_the_paired_optimum(trained, tmp_path, capsys):
    assert main(["eval", "compare", str(trained), "--episodes", "4", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "the exact optimum of each method's own episodes" in lines[0]
    rows = [line for line in lines if line.startswith("[")]
    assert len(rows) == 10 and all("% of it, items" in line for line in rows)
    header = (tmp_path / "compare.csv").read_text().splitlines()[0].split(",")
    assert {"optimum_mean", "fraction_of_optimum", "fraction_of_optimum_se"} <= set(header)
    args = ["eval", "compare", str(trained), "--episodes", "4", "--greedy", "--out", str(tmp_path)]
    assert main(args) == 0
    assert capsys.readouterr().out.startswith("greedy actions; optimum:")


def test_eval_argument_errors(trained, tmp_path, capsys):
    args = ["eval", "granularity", "--model", str(trained), "--out", str(tmp_path)]
    assert main(args) == 2
    assert "NAME=RUN" in capsys.readouterr().err
    args = ["eval", "compare", str(trained), "--ppo", str(trained), "--out", str(tmp_path)]
    assert main(args) == 2
    assert "is a GPB PPO run" in capsys.readouterr().err


def test_record_infer_align(trained, tmp_path, capsys):
    demos = tmp_path / "demos.json"
    assert (
        main(
            [
                "record",
                str(trained),
                "--preference",
                "0.7,0.3",
                "--episodes",
                "2",
                "--out",
                str(demos),
            ]
        )
        == 0
    )
    assert "recorded 2 episodes (50 steps)" in capsys.readouterr().out
    assert main(["infer", str(trained), "--demos", str(demos), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["true_preference"] == [0.7, 0.3] and summary["grid_points"] == 101
    assert 0 <= summary["error"] <= 1 and summary["num_transitions"] == 50
    assert main(["infer", str(trained), "--demos", str(demos)]) == 0
    assert "inferred preference [" in capsys.readouterr().out
    experts = tmp_path / "experts.json"
    experts.write_text(
        json.dumps(
            {
                "experts": [
                    {"name": "given", "preference": [0.2, 0.8]},
                    {"name": "shown", "demos": "demos.json", "steps": [0, 10]},
                ]
            }
        )
    )
    out = tmp_path / "align.json"
    assert (
        main(
            [
                "align",
                str(trained),
                "--experts",
                str(experts),
                "--episodes",
                "4",
                "--front-episodes",
                "2",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "shown: preference" in text and "inferred from its demonstrations" in text
    assert "mean: schedule" in text and "maxmin: schedule" in text
    saved = json.loads(out.read_text())
    assert [a["rule"] for a in saved["alignments"]] == ["mean", "maxmin"]
    assert saved["alignments"][0]["experts"][1]["inferred"] is True
    # the command is the API's align at the same seed and budgets: the same front, the same result
    from gpbppo.alignment.align import align, load_experts
    from gpbppo.policy import load_policy

    policy = load_policy(trained)
    api = align(policy, load_experts(experts, policy), "maxmin", 4, 0, front_episodes=2)
    assert api.to_dict() == saved["alignments"][1]
    # bad input: one line, exit 2
    experts.write_text(json.dumps({"experts": [{"name": "x", "preference": [0.5, 0.6]}]}))
    assert main(["align", str(trained), "--experts", str(experts)]) == 2
    assert "sums to" in capsys.readouterr().err
    assert main(["infer", str(trained), "--demos", str(tmp_path / "none.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_eval_infer_protocol(trained, tmp_path, capsys):
    ppo = tmp_path / "ppo"
    assert (
        main(["train", "--steps", "512", "--preference", "1,0", "--out", str(ppo), "--quiet"]) == 0
    )
    args = [
        "eval",
        "infer",
        str(trained),
        "--ppo",
        str(ppo),
        "--episodes",
        "2",
        "--counts",
        "1",
        "2",
    ]
    assert main([*args, "--out", str(tmp_path / "res")]) == 0
    assert "results written" in capsys.readouterr().out
    rows = (tmp_path / "res" / "inference.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2  # header + (gpb, ppo) x counts 1, 2
