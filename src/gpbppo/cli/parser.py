"""The ``gpbppo`` argument parser: each command module adds its own subparsers.

Building it imports no JAX (the command modules import the library inside their command
functions), so ``gpbppo --help`` and argument errors stay fast.
"""

from __future__ import annotations

import argparse

from gpbppo.cli import alignment, eval_protocols, evaluate, explorer, reproduce, scale, train


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpbppo",
        description="Generalized Preference-Based PPO: one policy for any preference over "
        "objectives.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    train.add_parsers(sub)  # quickstart, train
    evaluate.add_parsers(sub)  # evaluate, play
    eval_protocols.add_parser(sub)  # eval front | compare | granularity | ...
    alignment.add_parsers(sub)  # record, infer, align
    explorer.add_parser(sub)  # explore
    scale.add_parser(sub)  # sweep
    reproduce.add_parsers(sub)  # reproduce, report
    return parser
