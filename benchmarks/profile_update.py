"""Where a PPO update's time goes, per compiled op, in float32 and in bf16 (issue 17).

Usage: python benchmarks/profile_update.py [--env gather-2obj gather-3obj] [--updates 4]
           [--precisions float32 bf16] [--top 12]

For each environment and precision: ``--updates`` updates (Table A.1 settings, one compiled
``PPO.run``) are traced with ``jax.profiler`` after a warm-up call, and the trace is read back
in process (``jax.profiler.ProfileData``): every event named after an instruction of the
compiled program is that op's execution on XLA:CPU. Printed: the traced wall time per update,
the time per update of each kind of op (convolutions, matmuls, fusions holding either, other
fusions and elementwise ops, copies and transposes, the rest), with the operand types of the
convolutions and matmuls (to show which ran in bf16), then the ``--top`` ops by time with
their HLO. Times are summed over threads, so on 2 cores they can exceed the wall time; loops
and calls are not counted themselves (their ops are). The traced wall time includes the
profiler's own overhead: compare it with ``train_throughput.py`` for steps/s.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import tempfile
import time
from collections import defaultdict

import jax
from common import machine

from gpbppo.ppo import PPO, PPOConfig
from gpbppo.ppo.config import PRECISIONS

# "%name = type opcode(" in XLA's HLO text; fusions name the computation they call
_INSTRUCTION = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s*(.+?)\s+([\w\-]+)\((.*)$")
_COMPUTATION = re.compile(r"^\s*(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")
_CALLS = re.compile(r"calls=%?([\w.\-]+)")
_PRODUCTS = ("convolution", "dot")
# ops whose events span the ops they run (loops, branches, calls): not counted, or every op
# inside a loop would count twice
_CONTAINERS = ("while", "conditional", "call", "async-start", "async-done")


def hlo_ops(text: str) -> dict[str, dict]:
    """``{instruction name: {"opcode", "line", "products"}}`` of a compiled HLO module's text;
    ``products``: the convolution / dot instructions the op is or calls (fusions), each as
    ``"convolution bf16,bf16->f32"``."""
    computations: dict[str, list[str]] = defaultdict(list)
    instructions: dict[str, tuple[str, str, str]] = {}
    current = None
    for line in text.splitlines():
        match = _INSTRUCTION.match(line)
        if match:
            name, _, opcode, _ = match.groups()
            instructions[name] = (opcode, line.strip(), current)
            if current is not None:
                computations[current].append(name)
            continue
        match = _COMPUTATION.match(line)
        if match:
            current = match.group(1)

    def element_type(name: str) -> str:
        """The element type of instruction ``name``'s result (``bf16``, ``f32``, ...)."""
        line = instructions[name][1] if name in instructions else "= ?"
        return line.split("=", 1)[1].split()[0].split("[")[0]

    def operand_types(name: str, line: str) -> str:
        operands = re.findall(r"%([\w.\-]+)", line.split("(", 1)[1].split(")", 1)[0])
        return f"{','.join(element_type(o) for o in operands[:2])}->{element_type(name)}"

    def products(name: str, seen: set) -> list[str]:
        opcode, line, _ = instructions[name]
        if opcode in _PRODUCTS:
            return [f"{opcode} {operand_types(name, line)}"]
        found = []
        for called in _CALLS.findall(line):
            if called in seen:
                continue
            seen.add(called)
            for inner in computations.get(called, ()):
                found += products(inner, seen)
        return found

    return {
        name: {"opcode": opcode, "line": line, "products": products(name, set())}
        for name, (opcode, line, _) in instructions.items()
    }


def category(op: dict) -> str:
    kinds = {p.split()[0] for p in op["products"]}
    if op["opcode"] in _PRODUCTS:
        return "convolutions" if op["opcode"] == "convolution" else "matmuls"
    if "convolution" in kinds:
        return "fusions with a convolution"
    if "dot" in kinds:
        return "fusions with a matmul"
    if op["opcode"] in ("copy", "transpose"):
        return "copies and transposes"
    if op["opcode"] in ("fusion", "add", "multiply", "select", "maximum", "exponential"):
        return "other fusions and elementwise"
    return "the rest (sorts, scatters, reductions, custom calls, ...)"


def profile(env_id: str, precision: str, updates: int) -> tuple[float, dict[str, float], dict]:
    """``(traced wall seconds per update, seconds per update by op name, hlo_ops)``."""
    ppo = PPO.create(PPOConfig(env_id=env_id, precision=precision))
    runner = ppo.init(jax.random.PRNGKey(0))
    ops = hlo_ops(ppo._run[0].lower(runner, updates).compile().as_text())
    runner, _ = ppo.run(runner, updates)  # compile and warm up
    jax.block_until_ready(runner)
    folder = tempfile.mkdtemp(prefix="gpbppo-profile-")
    start = time.perf_counter()
    with jax.profiler.trace(folder):
        runner, _ = ppo.run(runner, updates)
        jax.block_until_ready(runner)
    wall = (time.perf_counter() - start) / updates
    (path,) = glob.glob(os.path.join(folder, "**", "*.xplane.pb"), recursive=True)
    seconds: dict[str, float] = defaultdict(float)
    for plane in jax.profiler.ProfileData.from_file(path).planes:
        for line in plane.lines:
            for event in line.events:
                if event.name in ops and ops[event.name]["opcode"] not in _CONTAINERS:
                    seconds[event.name] += event.duration_ns / 1e9 / updates
    return wall, dict(seconds), ops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=4)
    parser.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS))
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    print(machine())
    for env_id in args.env:
        for precision in args.precisions:
            wall, seconds, ops = profile(env_id, precision, args.updates)
            total = sum(seconds.values())
            print(
                f"\n{env_id} {precision}: {wall * 1e3:.0f} ms per update traced; ops "
                f"{total * 1e3:.0f} ms (summed over threads)"
            )
            by_category: dict[str, float] = defaultdict(float)
            types: dict[str, set] = defaultdict(set)
            for name, s in seconds.items():
                by_category[category(ops[name])] += s
                types[category(ops[name])].update(ops[name]["products"])
            for cat, s in sorted(by_category.items(), key=lambda item: -item[1]):
                kinds = ", ".join(sorted(types[cat]))
                print(
                    f"  {s * 1e3:8.1f} ms {s / total:4.0%}  {cat}"
                    + (f"  [{kinds}]" if kinds else "")
                )
            print(f"  top {args.top} ops:")
            for name, s in sorted(seconds.items(), key=lambda item: -item[1])[: args.top]:
                print(f"  {s * 1e3:8.2f} ms  {ops[name]['line'][:150]}")


if __name__ == "__main__":
    main()
