"""Gathering variants as data: files, one-line validation errors, registration, configs that
carry the whole variant, and a run of a variant reloaded from a copied directory in a new
process through the command line (docs/variants.md)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gpbppo
from gpbppo.cli import main
from gpbppo.envs.gathering import GatheringSpec
from gpbppo.envs.gathering.variants import Variant, load_variant
from gpbppo.envs.registry import canonical_id, env_kind, portable_env_id, spec_of
from gpbppo.evaluation.scenarios import region_preferences
from gpbppo.ppo.config import PPOConfig

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples" / "variants"
EXAMPLE = EXAMPLES / "four-regions.toml"

SMALL = """
name = "{name}"
height = 4
width = 5
num_objectives = 2
items_per_objective = 2
max_steps = 9
walls = '''
.....
.#.#.
.....
..#..
'''
region_map = ["00111", "00111", "00111", "00111"]
region_preferences = [[0.5, 0.5], [0.0, 1.0]]
"""


def write(tmp_path, text: str, name: str = "v.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_worked_example_loads_with_walls_four_regions_and_four_objectives():
    variant = load_variant(EXAMPLE)
    assert variant.name == "four-regions"
    spec = variant.spec
    assert (spec.height, spec.width) == (10, 10)
    assert (spec.num_objectives, spec.items_per_objective) == (4, 3)
    env, params = gpbppo.make(EXAMPLE)
    walls = np.asarray(params.walls)
    assert walls.sum() == 15 and walls[1:-1, 1:-1].any()  # interior walls
    assert set(np.unique(np.asarray(params.region_map))) == {0, 1, 2, 3}
    assert env.observation_shape == (10, 10, 6)
    np.testing.assert_array_equal(variant.region_preferences, np.eye(4))


def test_toml_and_json_files_give_the_same_variant(tmp_path):
    toml = load_variant(write(tmp_path, SMALL.format(name="small")))
    as_json = write(tmp_path, json.dumps(toml.to_dict()), "small.json")
    assert load_variant(as_json) == toml
    assert toml.spec.walls == (".....", ".#.#.", ".....", "..#..")
    # without a name the file's stem names it
    unnamed = write(tmp_path, SMALL.replace('name = "{name}"\n', ""), "stem-named.toml")
    assert load_variant(unnamed).name == "stem-named"


BAD = [
    ("height = 4", "height = 0", "height must be a positive integer, got 0"),
    ("height = 4", "height = true", "height must be a positive integer, got True"),
    ("height = 4", "height = 5", "walls has 4 lines, expected height 5"),
    (".#.#.", ".#.#..", r"walls line 2 \('.#.#..'\) has 6 characters, expected width 5"),
    ("..#..", "..x..", r"walls line 4 \('..x..'\) column 3: 'x' is not '.' \(free\) or '#'"),
    ('"00111", "00111", "00111"', '"00111", "00a11", "00111"', "region_map line 2 .* 'a'"),
    ('"00111", "00111", "00111"', '"00111", "00111", "00311"', r"never region\(s\) \[2\]"),
    ("[0.0, 1.0]]", "[0.2, 0.9]]", r"region_preferences row 1 \(region 1\).*not on the simplex"),
    ("[0.0, 1.0]]", "[0.0, 1.0], [1.0, 0.0]]", r"region_preferences has shape \(3, 2\)"),
    ("max_steps = 9", "max_step = 9", "unknown field 'max_step' .did you mean 'max_steps'"),
    ("max_steps = 9", "", "missing field.s. max_steps"),
    ("items_per_objective = 2", "items_per_objective = 9", "grid has 17 free cells but needs 19"),
    ('name = "{name}"', 'name = "gather-2obj"', "may not be a preset's, end in a version"),
    ('name = "{name}"', 'name = "mine-v1"', "may not be a preset's, end in a version"),
    ('name = "{name}"', 'name = "my variant"', "name 'my variant' must be letters"),
    ("max_steps = 9", "max_steps = [9", "not valid TOML"),
]


@pytest.mark.parametrize("old, new, message", BAD, ids=[b[2][:30] for b in BAD])
def test_validation_errors_name_the_field_and_the_map_line(tmp_path, old, new, message):
    text = SMALL.replace(old, new)
    assert text != SMALL
    path = write(tmp_path, text.format(name="bad"))
    with pytest.raises(ValueError, match=message) as err:
        load_variant(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_register_makes_a_name_that_every_id_function_takes():
    spec = GatheringSpec(5, 5, 3, 1, 7, walls=(".....", ".#...", ".....", "...#.", "....."))
    assert gpbppo.register("reg-test", spec) == "reg-test"
    assert gpbppo.register("reg-test", spec) == "reg-test"  # the same again: fine
    assert canonical_id("reg-test") == "reg-test" and spec_of("reg-test") == spec
    kind = env_kind("reg-test")
    assert kind.gathering and kind.is_jax
    env, _ = gpbppo.make("reg-test", max_steps=3)
    assert env.num_objectives == 3
    np.testing.assert_allclose(region_preferences("reg-test"), [[1 / 3] * 3])  # one region
    with pytest.raises(ValueError, match="a different variant is already registered"):
        gpbppo.register("reg-test", GatheringSpec(5, 5, 2, 1, 7))
    gpbppo.register("reg-test", GatheringSpec(5, 5, 2, 1, 7), overwrite=True)
    assert spec_of("reg-test").num_objectives == 2
    banded = GatheringSpec(2, 4, 2, 1, 5, region_map=("0011", "0011"))
    gpbppo.register("reg-banded", banded)
    with pytest.raises(ValueError, match="has 2 regions but no region_preferences"):
        region_preferences("reg-banded")
    gpbppo.register("reg-banded", banded, region_preferences=[[1, 0], [0, 1]], overwrite=True)
    np.testing.assert_array_equal(region_preferences("reg-banded"), np.eye(2))
    with pytest.raises(ValueError, match="may not be a preset's"):
        gpbppo.register("gather-3obj", spec)


def test_configs_hold_the_name_and_write_the_whole_variant(tmp_path):
    path = write(tmp_path, SMALL.format(name="cfg-small"))
    config = PPOConfig(env_id=str(path), total_steps=512)
    assert config.env_id == "cfg-small"
    data = json.loads(json.dumps(config.to_dict()))
    assert data["env_id"] == load_variant(path).to_dict()
    assert PPOConfig.from_dict(data) == config
    # a spec object or a dict stands for itself, named after its content when unnamed
    spec = GatheringSpec(4, 4, 2, 1, 6)
    by_spec = PPOConfig(env_id=spec)
    assert by_spec.env_id.startswith("variant-") and spec_of(by_spec.env_id) == spec
    assert PPOConfig(env_id=Variant("x", spec).to_dict() | {"name": None}).env_id == by_spec.env_id
    # presets and MO-Gymnasium ids stay plain strings, in the config and in run files
    assert PPOConfig(env_id="gather-3obj").to_dict()["env_id"] == "gather-3obj"
    assert portable_env_id("four-room-v0") == "four-room-v0"


def run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "gpbppo", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=900,
    )


def _train_copy_and_forget(tmp_path, train) -> Path:
    """Train the worked example from its file with ``train(args, cwd)``, copy the run
    directory where no file is, delete the original; returns the copy's parent."""
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(EXAMPLE, work / "four-regions.toml")
    train(("train", "--env", "four-regions.toml", "--steps", "512", "--out", "run"), work)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copytree(work / "run", elsewhere / "run")
    shutil.rmtree(work)  # neither the file nor the original run exists any more
    run_json = json.loads((elsewhere / "run" / "run.json").read_text())
    assert run_json["config"]["env_id"] == load_variant(EXAMPLE).to_dict()
    return elsewhere


W = "0.4,0.3,0.2,0.1"


def _evaluate_in_a_new_process(cwd: Path) -> None:
    result = run_cli("evaluate", "run", "--preference", W, "--episodes", "8", "--json", cwd=cwd)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["env_id"] == "four-regions"
    row = report["results"][0]
    assert row["preference"] == [0.4, 0.3, 0.2, 0.1] and len(row["objective_means"]) == 4
    assert 0 <= row["return_mean"] <= row["optimum_mean"] <= 3


@pytest.mark.slow  # ~90 s on the loaded 2-core machine: two programs compiled
def test_a_variant_run_reloads_from_a_copied_directory_in_a_new_process(tmp_path, monkeypatch):
    """Issue 18's must-show: the worked example (walls, 4 regions, 4 objectives) trained from
    its file (one update, here), its run directory copied where no file is, and evaluated
    there by a fresh process through the command line."""

    def train(args, cwd):
        monkeypatch.chdir(cwd)
        assert main([*args, "--quiet"]) == 0

    _evaluate_in_a_new_process(_train_copy_and_forget(tmp_path, train))


@pytest.mark.slow
def test_a_variant_run_from_the_cli_records_and_infers_in_new_processes(tmp_path):
    """The same, every command in its own process, plus record and infer (~4 min loaded)."""

    def train(args, cwd):
        result = run_cli(*args, "--quiet", cwd=cwd)
        assert result.returncode == 0, result.stderr
        assert "on four-regions for 512 steps" in result.stdout

    elsewhere = _train_copy_and_forget(tmp_path, train)
    _evaluate_in_a_new_process(elsewhere)
    record = ("record", "run", "--preference", W, "--episodes", "2", "--out", "demos.npz")
    result = run_cli(*record, cwd=elsewhere)
    assert result.returncode == 0, result.stderr
    result = run_cli("infer", "run", "--demos", "demos.npz", "--json", cwd=elsewhere)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["true_preference"] == [0.4, 0.3, 0.2, 0.1]
