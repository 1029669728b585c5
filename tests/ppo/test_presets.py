"""Config presets (``gpbppo.presets``): a preset's values over the defaults, the caller's over
the preset's, and the preset's name recorded in run.json and checkpoints."""

import json
from pathlib import Path

import pytest
from conftest import TINY

from gpbppo import presets
from gpbppo.checkpoint import latest_checkpoint, read_checkpoint
from gpbppo.cli import main
from gpbppo.cli.train import _default_preset
from gpbppo.ppo import PPOConfig
from gpbppo.presets import ALIGNED, PRESETS, THESIS, Preset

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples" / "variants"


def test_thesis_preset_is_table_a1():
    assert PPOConfig.from_preset(THESIS) == PPOConfig()
    assert PPOConfig().preset == THESIS


def test_preset_values_then_the_callers_win(monkeypatch):
    monkeypatch.setitem(
        PRESETS, "wide", Preset("wide", {"learning_rate": 1e-3, "num_envs": 32}, "a test preset")
    )
    config = PPOConfig.from_preset("wide", num_envs=8)
    assert (config.preset, config.learning_rate, config.num_envs) == ("wide", 1e-3, 8)
    assert config.gamma == PPOConfig().gamma


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown preset 'nope' \\(known: thesis"):
        PPOConfig.from_preset("nope")
    with pytest.raises(ValueError, match="unknown preset"):
        PPOConfig(preset="nope").validate()


def test_old_run_files_without_a_preset_load_as_thesis():
    data = PPOConfig().to_dict()
    del data["preset"]
    assert PPOConfig.from_dict(data).preset == THESIS


def test_train_records_the_preset_and_flags_win_over_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(
        PRESETS,
        "wide",
        Preset("wide", {"learning_rate": 2e-3, "num_envs": 8, "gamma": 0.9}, "a test preset"),
    )
    out = tmp_path / "run"
    steps = str(TINY["total_steps"])
    args = ["train", "--preset", "wide", "--steps", steps, "--num-envs", "4", "--out", str(out)]
    tiny = [
        f"--set={name}={list(value) if isinstance(value, tuple) else value}"
        for name, value in TINY.items()
        if name not in ("total_steps", "num_envs")
    ]
    assert main([*args, *tiny, "--quiet"]) == 0
    assert "(preset wide)" in capsys.readouterr().out
    config = json.loads((out / "run.json").read_text())["config"]
    assert config["preset"] == "wide"
    assert (config["learning_rate"], config["gamma"], config["num_envs"]) == (2e-3, 0.9, 4)
    meta, _ = read_checkpoint(latest_checkpoint(out))
    assert meta["config"]["preset"] == "wide"


def test_preset_is_not_a_set_field(tmp_path, capsys):
    assert main(["train", "--set", "preset=thesis", "--out", str(tmp_path / "r")]) == 2
    assert "--preset" in capsys.readouterr().err


def test_presets_module_lists_its_names():
    assert THESIS in presets.preset_names()


def test_the_aligned_preset_is_the_thesis_with_the_ablations_best_arms():
    config = PPOConfig.from_preset(ALIGNED)
    changed = {
        name: value
        for name, value in config.to_dict().items()
        if value != PPOConfig().to_dict()[name] and name != "preset"
    }
    assert changed == {
        "observe_time": True,
        "preference_input": "scaled",
        "egocentric": True,
        "mask_no_ops": True,
        "learning_rate": 1e-3,
        "sample_symmetry": "auto",
        "direction_logits": True,
    }
    assert config.validate(2).preset == ALIGNED


@pytest.mark.parametrize(
    ("env_id", "expected"),
    [
        (None, ALIGNED),  # the default environment, gather-2obj
        ("gather-3obj", ALIGNED),
        ("gather-2obj-v0", ALIGNED),
        (str(EXAMPLES / "four-regions.toml"), ALIGNED),  # a variant file is a gathering grid too
        ("deep-sea-treasure-v0", THESIS),  # the aligned options need a grid's item planes
        ("mo-hopper-2obj-v5", THESIS),
        ("no-such-env", THESIS),  # refused later, by the config's validation, in one line
    ],
)
def test_a_run_naming_no_preset_starts_from_its_environments(env_id, expected):
    assert _default_preset(env_id) == expected


def test_train_without_a_preset_records_the_aligned_one(tmp_path, capsys):
    out = tmp_path / "run"
    tiny = [
        f"--set={name}={list(value) if isinstance(value, tuple) else value}"
        for name, value in TINY.items()
        if name not in ("total_steps", "num_envs")
    ]
    tiny += ["--steps", str(TINY["total_steps"]), "--num-envs", "4", "--quiet"]
    assert main(["train", "--out", str(out), *tiny]) == 0
    assert f"(preset {ALIGNED})" in capsys.readouterr().out
    config = json.loads((out / "run.json").read_text())["config"]
    assert (
        config["preset"],
        config["observe_time"],
        config["preference_input"],
        config["egocentric"],
        config["mask_no_ops"],
        config["sample_symmetry"],
        config["direction_logits"],
    ) == (ALIGNED, True, "scaled", True, True, "auto", True)
    # a flag given still wins over the preset's value
    out = tmp_path / "thesis-lr"
    assert main(["train", "--lr", "3e-4", "--out", str(out), *tiny]) == 0
    config = json.loads((out / "run.json").read_text())["config"]
    assert (config["preset"], config["learning_rate"]) == (ALIGNED, 3e-4)
