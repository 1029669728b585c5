"""``--help`` of every ``gpbppo`` command and subcommand, the ``eval`` protocols table, and a
parser that imports no JAX (so that ``--help`` and argument errors stay fast)."""

import argparse
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from gpbppo.cli import main
from gpbppo.cli.eval_protocols import PROTOCOLS
from gpbppo.cli.parser import build_parser

COMMANDS = {
    "quickstart",
    "train",
    "evaluate",
    "optimum",
    "play",
    "eval",
    "record",
    "infer",
    "align",
    "explore",
    "sweep",
    "sweep-report",
    "reproduce",
    "report",
}


def command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """Every command path of the parser: ``("train",)``, ``("eval", "front")``, ..."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from command_paths(sub, (*prefix, name))


PATHS = list(command_paths(build_parser()))


def test_the_paths_are_every_command_and_protocol():
    assert {p[0] for p in PATHS} == COMMANDS
    assert [p[1] for p in PATHS if len(p) == 2] == list(PROTOCOLS)
    assert set(PROTOCOLS) == {
        "front",
        "compare",
        "granularity",
        "time-shift",
        "region-shift",
        "curve",
        "infer",
    }


@pytest.mark.parametrize("path", [(), *PATHS], ids=lambda p: " ".join(p) or "gpbppo")
def test_help(path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*path, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {' '.join(('gpbppo', *path))} ")
    assert "-h, --help" in out


def test_help_through_the_entry_point():
    result = subprocess.run(
        [sys.executable, "-m", "gpbppo.cli", "eval", "region-shift", "--help"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0 and "--lookahead" in result.stdout and not result.stderr


def test_building_the_parser_imports_no_jax():
    """The command modules import the library inside their functions; this runs the parser
    with a bare ``gpbppo`` package (no ``gpbppo/__init__``) and checks what got imported."""
    import gpbppo

    code = f"""
import sys, types
package = types.ModuleType("gpbppo")
package.__path__ = [{str(Path(gpbppo.__file__).parent)!r}]
sys.modules["gpbppo"] = package
from gpbppo.cli.parser import build_parser
parser = build_parser()
for argv in (["train", "--help"], ["sweep", "--help"], ["eval", "front", "--help"]):
    try:
        parser.parse_args(argv)
    except SystemExit:
        pass
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("jax", "flax", "optax", "numpy"))
print("HEAVY", heavy)
"""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert "HEAVY []" in result.stdout


def test_a_protocol_runs_its_table_entry(monkeypatch, tmp_path, capsys):
    seen = []
    entry = PROTOCOLS["front"]
    recorder = dataclasses.replace(entry, run=lambda args, load, out: seen.append((args, out)))
    monkeypatch.setitem(PROTOCOLS, "front", recorder)
    assert main(["eval", "front", "RUN", "--out", str(tmp_path / "res")]) == 0
    ((args, out),) = seen
    assert (args.run, args.episodes, out) == ("RUN", entry.episodes, tmp_path / "res")
    assert "results written to" in capsys.readouterr().out
