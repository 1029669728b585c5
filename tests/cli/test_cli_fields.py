"""The config fields as the command line reads them (``gpbppo.cli.fields``): the same as
``PPOConfig``'s, each documented, and one value grammar for ``--set``, ``--grid`` and flags."""

import argparse
import dataclasses
import re
import typing

import pytest

from gpbppo.cli import main
from gpbppo.cli.fields import config_fields, parse_overrides, parse_value, split_values
from gpbppo.cli.parser import build_parser
from gpbppo.cli.scale import parse_grid
from gpbppo.cli.train import TRAIN_FLAGS
from gpbppo.ppo.config import POSITIVE_INTS, PPOConfig

KINDS = {
    int: ("int", None, False),
    float: ("float", None, False),
    bool: ("bool", None, False),
    str: ("str", None, False),
    tuple[int, ...]: ("tuple", "int", False),
    tuple[float, ...] | None: ("tuple", "float", True),
}


def test_fields_read_from_the_source_are_the_dataclass_fields():
    fields = config_fields()
    hints = typing.get_type_hints(PPOConfig)
    assert list(fields) == [f.name for f in dataclasses.fields(PPOConfig)]
    for f in dataclasses.fields(PPOConfig):
        read = fields[f.name]
        assert read.default == f.default and type(read.default) is type(f.default), f.name
        assert (read.kind, read.element, read.optional) == KINDS[hints[f.name]], f.name
        assert read.positive == (f.name in POSITIVE_INTS), f.name


def subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices[name]


def test_every_config_field_has_help_text():
    train = subparser(build_parser(), "train")
    flags = {action.dest: action for action in train._actions}
    for name, field in config_fields().items():
        assert len(field.doc) > 10 and "\n" not in field.doc, name
        if name in TRAIN_FLAGS:  # a flag of its own, its help the docstring
            assert flags[name].option_strings == [TRAIN_FLAGS[name]], name
            assert flags[name].help.startswith(field.doc.replace("%", "%%")), name
        else:  # listed under train --help for --set, with its docstring
            assert f"  {name}={field.metavar} (default {field.format(field.default)}): " in (
                train.epilog
            ), name
            assert field.doc in train.epilog, name
    assert "num_minibatches=INT (default 4): Minibatches per epoch" in train.format_help()


@pytest.mark.parametrize(
    "name, text, value",
    [
        ("num_steps", "64", 64),
        ("total_steps", "9e6", 9_000_000),
        ("total_steps", "9_000_000", 9_000_000),
        ("gamma", "0.99", 0.99),
        ("gamma", "1", 1.0),
        ("learning_rate", "3e-4", 3e-4),
        ("anneal_lr", "false", False),
        ("anneal_lr", "True", True),
        ("sampling", "0.05", "0.05"),  # a string field keeps the text: not the number 0.05
        ("env_id", "four-room-v0", "four-room-v0"),
        ("mlp_features", "[64,64]", (64, 64)),
        ("mlp_features", "[64, 32]", (64, 32)),
        ("conv_features", "16x16", (16, 16)),
        ("conv_features", "8", (8,)),
        ("preference", "[0.7,0.3]", (0.7, 0.3)),
        ("preference", "none", None),
        ("preference", "null", None),
    ],
)
def test_good_values(name, text, value):
    parsed = parse_value(name, text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize(
    "name, text, expected",
    [
        ("num_steps", "1.5", "a positive integer"),
        ("num_steps", "0", "a positive integer"),
        ("num_steps", "many", "a positive integer"),
        ("gamma", "high", "a finite number"),
        ("gamma", "nan", "a finite number"),
        ("anneal_lr", "yes", "true or false"),
        ("anneal_lr", "1", "true or false"),
        ("normalize_rewards", "", "true or false"),
        ("mlp_features", "[64,a]", "a tuple of integers"),
        ("mlp_features", "64,64", "a tuple of integers"),  # commas need the brackets
        ("conv_features", "", "a tuple of integers"),
        ("preference", "[0.7,x]", "none or a tuple of numbers"),
    ],
)
def test_bad_values_name_field_value_and_type(name, text, expected):
    with pytest.raises(ValueError) as err:
        parse_value(name, text)
    message = str(err.value)
    assert message.startswith(f"--set {name}: expected {expected}")
    assert message.endswith(f", got {text!r}") and "\n" not in message


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("num_envs", "1e20", "at most 4,096 (a memory guard), got '1e20'"),
        ("trunk_features", "2e8", "at most 8,192 (a memory guard)"),
        ("resample_every", "9223372036854775808", "at most 2,147,483,647"),
        ("conv_features", "[8,4096]", "each entry at most 1,024"),
        ("mlp_features", "x".join(["8"] * 17), "of at most 16 entries"),
        ("max_grad_norm", "0", "expected a finite number > 0, got '0'"),
        ("learning_rate", "-1e-3", "expected a finite number > 0"),
        ("learning_rate", "1e400", "expected a finite number > 0"),
    ],
)
def test_limits_and_degenerate_values_are_refused(name, text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_value(name, text)


def test_the_limits_admit_the_thesis_and_mujoco_settings():
    for name, text in [("num_envs", "4096"), ("num_steps", "1024"), ("trunk_features", "8192")]:
        assert parse_value(name, text) == int(text)
    assert parse_value("mlp_features", "[256,256]") == (256, 256)


def test_overrides_and_their_refusals():
    overrides = parse_overrides(["gamma=0.99", "mlp_features=[64,64]", "gamma=0.9"])
    assert overrides == {"gamma": 0.9, "mlp_features": (64, 64)}  # the last one wins
    assert PPOConfig(**overrides).validate().gamma == 0.9
    for items, message in [
        (["gamma"], "--set takes FIELD=VALUE with a config field, got 'gamma'"),
        (["=1"], "--set takes FIELD=VALUE"),
        (["colour=red"], "--set 'colour': unknown config field; --set takes FIELD=VALUE"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_overrides(items)
    with pytest.raises(ValueError, match="--set num_envs: give it with --num-envs"):
        parse_overrides(["num_envs=4"], flags={"num_envs": "--num-envs"})


def test_grid_values_use_the_same_grammar():
    assert split_values("[64,64],[32],(8, 8)") == ["[64,64]", "[32]", "(8, 8)"]
    grid = parse_grid(
        [
            "learning_rate=1e-3,3e-4",
            "num_envs=8,16",
            "anneal_lr=false,true",
            "conv_features=8x8,16",
            "mlp_features=[64,64],[32]",
        ]
    )
    assert grid == {
        "learning_rate": [1e-3, 3e-4],
        "num_envs": [8, 16],
        "anneal_lr": [False, True],
        "conv_features": [(8, 8), (16,)],
        "mlp_features": [(64, 64), (32,)],
    }
    for items, message in [
        (["lr=1"], "--grid 'lr': unknown config field; --grid takes FIELD=V1,V2"),
        (["num_envs=8,1.5"], "--grid num_envs: expected a positive integer, got '1.5'"),
        (["anneal_lr=yes"], "--grid anneal_lr: expected true or false, got 'yes'"),
        (["learning_rate"], "--grid takes FIELD=V1,V2"),
        (["learning_rate="], "--grid takes FIELD=V1,V2"),
        (["preference=[1,0]"], "preference cannot be swept"),
        (["total_steps=1e5"], r"cannot be swept \(give it with --steps\)"),
        (["gamma=0.9", "gamma=0.99"], "twice"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_grid(items)


def test_flags_take_their_type_from_the_dataclass_and_their_default_from_the_preset():
    parser = build_parser()
    defaults = PPOConfig()
    args = parser.parse_args(["train", "--out", "x"])
    # not given: None, so that the preset's value applies (the preset: chosen by the env)
    for name in ("env_id", "rollout", "total_steps", "sampling", "num_envs", "learning_rate"):
        assert getattr(args, name) is None, name
    assert args.preference is None and args.preset is None
    help_text = parser._subparsers._group_actions[0].choices["train"].format_help()
    assert "(default: 9000000)" in help_text  # the help still shows the thesis' values
    args = parser.parse_args(["train", "--steps", "1e6", "--lr", "1e-3", "--env", "four-room-v0"])
    assert (args.total_steps, args.learning_rate, args.env_id) == (1_000_000, 1e-3, "four-room-v0")
    args = parser.parse_args(["quickstart"])  # its own budget, the dataclass's num_envs
    assert (args.total_steps, args.learning_rate, args.num_envs) == (500_000, 1e-3, 16)
    args = parser.parse_args(["sweep", "--out", "x"])
    assert (args.env_id, args.total_steps) == (defaults.env_id, 500_000)


@pytest.mark.parametrize(
    "flag, text, message",
    [
        ("--steps", "-5", "argument --steps: expected a positive integer, got '-5'"),
        ("--num-envs", "2.5", "argument --num-envs: expected a positive integer, got '2.5'"),
        ("--lr", "fast", "argument --lr: expected a finite number > 0, got 'fast'"),
    ],
)
def test_bad_flag_values_exit_2(flag, text, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", flag, text, "--out", "x"])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "command, item, message",
    [
        ("train", "gamma=high", "--set gamma: expected a finite number, got 'high'"),
        ("train", "num_steps=1.5", "--set num_steps: expected a positive integer, got '1.5'"),
        ("train", "anneal_lr=yes", "--set anneal_lr: expected true or false, got 'yes'"),
        ("train", "mlp_features=[a]", "--set mlp_features: expected a tuple of integers"),
        ("train", "preference=[1,0]", "--set preference: give it with --preference"),
        ("train", "total_steps=100", "--set total_steps: give it with --steps"),
        ("sweep", "preference=[1,x]", "--set preference: expected none or a tuple of numbers"),
        ("sweep", "clip=0.2", "--set 'clip': unknown config field"),
    ],
)
def test_bad_set_is_one_line_and_exit_2(command, item, message, capsys):
    assert main([command, "--set", item, "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_grid_is_one_line_and_exit_2(tmp_path, capsys):
    args = ["sweep", "--grid", "ent_coef=0.0,much", "--out", str(tmp_path), "--backend", "local"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == "gpbppo sweep: error: --grid ent_coef: expected a finite number, got 'much'"
