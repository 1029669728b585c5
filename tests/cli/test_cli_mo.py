"""The command line on MO-Gymnasium environments: train (JAX port or host), evaluate with
MORL-Baselines' protocol, config fields from --set, trackers, and refusals with one line."""

import json

import pytest

pytest.importorskip("mo_gymnasium")

from gpbppo.cli import main  # noqa: E402
from gpbppo.policy import load_policy  # noqa: E402

SMALL = ["--set", "num_steps=16", "--set", "mlp_features=[16]", "--set", "head_features=16"]


@pytest.fixture(scope="module")
def host_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mo") / "dst-host"
    args = ["train", "--env", "deep-sea-treasure-v0", "--rollout", "host", "--steps", "2048"]
    assert main([*args, *SMALL, "--num-envs", "4", "--out", str(out), "--quiet"]) == 0
    return out


def test_train_on_the_host_with_set_fields(host_run):
    policy = load_policy(host_run)
    assert policy.config.rollout == "host" and policy.env_params is None
    assert policy.config.mlp_features == (16,) and policy.config.num_steps == 16
    assert policy.meta["update"] == 2048 // (4 * 16)


def test_evaluate_runs_the_morl_baselines_protocol(host_run, capsys):
    assert main(["evaluate", str(host_run), "--weights", "8", "--episodes", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    # MORL-Baselines' defaults: the policy's own discount, EUM over 50 equally spaced weights
    assert report["reference_point"] == [0.0, -25.0] and report["gamma"] == 0.995
    assert report["gamma_source"] == "the policy's" and report["eum_weights"] == 50
    assert len(report["weights"]) == 8 and len(report["discounted_returns"]) == 8
    metrics = report["metrics"]
    assert {"eval/hypervolume", "eval/eum", "eval/hypervolume_fraction"} <= set(metrics)
    assert 0 <= metrics["eval/hypervolume_fraction"] <= 1 + 1e-9
    assert main(["evaluate", str(host_run), "--weights", "4", "--ref-point", "0,-50"]) == 0
    out = capsys.readouterr().out
    assert "reference point [0,-50]" in out and "eval/eum" in out
    assert "gamma 0.995 (the policy's)" in out
    assert "EUM over 50 equally spaced weights (MORL-Baselines' default)" in out


def test_evaluate_writes_the_front_per_weight(host_run, tmp_path, capsys):
    from gpbppo.results_io import read_csv, read_json

    args = ["evaluate", str(host_run), "--weights", "4", "--episodes", "1", "--json"]
    assert main([*args, "--gamma", "0.9", "--eum-weights", "0", "--out", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["gamma"] == 0.9 and report["gamma_source"] == "--gamma"
    assert report["eum_weights"] == 4 and report["eum_weights_source"] == "the evaluated weights"
    rows = read_csv(tmp_path / "front.csv")
    assert len(rows) == 4
    assert {"preference_0", "preference_1", "return_0", "discounted_return_1"} <= set(rows[0])
    for row, point in zip(rows, report["discounted_returns"], strict=True):
        assert [float(row["discounted_return_0"]), float(row["discounted_return_1"])] == point
    saved = read_json(tmp_path / "front.json")
    assert saved["metrics"] == report["metrics"] and saved["gamma"] == 0.9
    assert [r["discounted_return"] for r in saved["front"]] == report["discounted_returns"]
    # by default beside the run's metrics.jsonl
    assert main(["evaluate", str(host_run), "--weights", "2", "--episodes", "1"]) == 0
    assert "front per weight" in capsys.readouterr().out
    assert (host_run / "evaluation" / "front.csv").exists()
    assert (host_run / "evaluation" / "front.json").exists()
    # the gathering grids' options are refused on these environments, in one line
    for flag in ("--rollout-improvement", "--discounted-optimum"):
        assert main(["evaluate", str(host_run), flag]) == 2
        err = capsys.readouterr().err
        errors = [line for line in err.splitlines() if "error:" in line]  # beside Gym's warnings
        assert len(errors) == 1 and f"{flag} is defined for the gathering grids" in errors[0]
        assert "Traceback" not in err


def test_morl_baselines_and_gpbppo_evaluate_agree_by_default(host_run, capsys):
    """MORL-Baselines' ``policy_evaluation_mo`` at each weight, its EUM over its 50 equally
    spaced weights and its hypervolume equal ``gpbppo evaluate``'s defaults."""
    pytest.importorskip("torch")
    evaluation = pytest.importorskip("morl_baselines.common.evaluation")
    indicators = pytest.importorskip("morl_baselines.common.performance_indicators")
    weights_mod = pytest.importorskip("morl_baselines.common.weights")
    import mo_gymnasium
    import numpy as np

    args = ["evaluate", str(host_run), "--weights", "6", "--episodes", "2", "--json"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    policy = load_policy(host_run)
    env = mo_gymnasium.make("deep-sea-treasure-v0")
    theirs = []
    for w in np.asarray(report["weights"], np.float32):
        *_, vec_disc = evaluation.policy_evaluation_mo(policy, env, w, rep=2)
        theirs.append(vec_disc)
    np.testing.assert_allclose(theirs, report["discounted_returns"], rtol=1e-5, atol=1e-6)
    eum = indicators.expected_utility(theirs, weights_mod.equally_spaced_weights(2, 50))
    assert report["metrics"]["eval/eum"] == pytest.approx(eum, rel=1e-5, abs=1e-6)
    hv = indicators.hypervolume(np.array([0.0, -25.0]), theirs)
    assert report["metrics"]["eval/hypervolume"] == pytest.approx(hv, rel=1e-5, abs=1e-6)


def test_train_logs_tensorboard_and_in_training_evaluation(tmp_path):
    pytest.importorskip("tensorboardX")
    out = tmp_path / "rg"
    args = ["train", "--env", "resource-gathering-v0", "--steps", "2048", "--num-envs", "4"]
    track = ["--track", "tensorboard", "--eval-every", "16", "--eval-weights", "3"]
    assert main([*args, *SMALL, *track, "--eval-episodes", "1", "--out", str(out), "--quiet"]) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows if "eval/hypervolume" in r] == [16, 32]
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--env", "four-room-v0", "--rollout", "jax", "--out", "x"], "no JAX version"),
        (["train", "--env", "gather-2obj", "--rollout", "host", "--out", "x"], "JAX only"),
        (["train", "--set", "colour=red", "--out", "x"], "--set takes FIELD=VALUE"),
        (["train", "--set", "gamma=high", "--out", "x"], "gamma: expected a finite number"),
        (
            ["train", "--set", "num_envs=32", "--out", "x"],
            "--set num_envs: give it with --num-envs",
        ),
        (["train", "--set", "mlp_features=[0]", "--out", "x"], "mlp_features must be positive"),
    ],
)
def test_bad_mo_input_is_one_line_and_exit_2(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # "--out x": whatever a refusal leaves, not in the checkout
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


# MO-Gymnasium's Deep Sea Treasure builds a float64 Box (its warning is not the command's line)
@pytest.mark.filterwarnings("ignore:.*precision lowered by casting")
@pytest.mark.parametrize(
    "command",
    [
        ["play", "RUN", "--preference", "0.5,0.5"],
        ["eval", "compare", "RUN", "--out", "OUT"],
        ["record", "RUN", "--preference", "0.5,0.5", "--out", "OUT/d.npz"],
        ["explore", "RUN"],
    ],
)
def test_gathering_only_commands_refuse_other_envs(host_run, tmp_path, command, capsys):
    args = [str(host_run) if a == "RUN" else a.replace("OUT", str(tmp_path)) for a in command]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "needs a policy trained on a gathering environment" in err
    assert "deep-sea-treasure-v0" in err and len(err.strip().splitlines()) == 1


def test_symmetry_is_refused_for_a_vector_environments_run(host_run, capsys):
    assert main(["evaluate", str(host_run), "--symmetry", "flips"]) == 2
    err = capsys.readouterr().err.strip().splitlines()  # after MO-Gymnasium's own warning
    assert "--symmetry maps a gathering grid; deep-sea-treasure-v0 is not one" in err[-1]


def test_without_mo_gymnasium_the_error_names_the_extra(monkeypatch, capsys, tmp_path):
    import sys

    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "gpbppo.envs.mo_gym", None)  # as if not installed
    assert main(["train", "--env", "four-room-v0", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert "MO-Gymnasium is not installed: pip install 'gpbppo[gym]'" in err
