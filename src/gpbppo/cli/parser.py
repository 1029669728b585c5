"""The ``gpbppo`` argument parser: each command module adds its own subparsers.

Building it imports no JAX (the command modules import the library inside their command
functions), so ``gpbppo --help`` and argument errors stay fast. An argument error is one line
(``Parser.error``) naming the command and pointing at its ``--help``, not the usage block.
"""

from __future__ import annotations

import argparse

from gpbppo.cli import (
    alignment,
    eval_protocols,
    evaluate,
    explorer,
    optimum,
    reproduce,
    scale,
    train,
)


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line: ``gpbppo train: error: argument --steps:
    expected ... (see gpbppo train --help)``, exit status 2. Subparsers are of this class too
    (argparse makes them of their parent's)."""

    def error(self, message: str):
        message = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="gpbppo",
        description="Generalized Preference-Based PPO: one policy for any preference over "
        "objectives.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    train.add_parsers(sub)  # quickstart, train
    evaluate.add_parsers(sub)  # evaluate, play
    optimum.add_parser(sub)  # optimum
    eval_protocols.add_parser(sub)  # eval front | compare | granularity | ...
    alignment.add_parsers(sub)  # record, infer, align
    explorer.add_parser(sub)  # explore
    scale.add_parser(sub)  # sweep
    reproduce.add_parsers(sub)  # reproduce, report
    return parser
