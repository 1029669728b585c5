"""Whole-process training time: ``gpbppo train`` end to end against the PyTorch peer's whole
process on the same work, with JAX's persistent compilation cache cold and warm (issue 17).

Usage: python benchmarks/whole_process.py [--steps 2e5 2e6] [--env gather-2obj]
           [--torch-threads N] [--off] [--no-torch]

For each ``--steps N``, in one invocation, each a fresh process timed from start to exit:

- ``cold``: ``python -m gpbppo.cli train --env ENV --steps N --quiet --out DIR`` with an empty
  cache folder (``GPBPPO_COMPILATION_CACHE``): it compiles every program and writes it;
- ``warm``: the same command again (a new run directory), loading the programs from that folder;
- ``off`` (with ``--off``): the same with the cache off, as before the cache existed;
- ``peer``: the PyTorch reference (``peers/torch_ppo.py``) training the same config for N steps
  (``torch_ppo.train(ENV, N)``), imports included: its whole process. Its import time alone (a
  process that imports it and exits) is printed beside it.

It prints the wall seconds of each and the ratios peer / ours (above 1: ours is faster). Our
process also writes its run directory (run.json, metrics, checkpoints), the peer's nothing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import PEERS, machine, torch_available

# the cache variables of the parent must not leak into the measured processes
_JAX_CACHE_VARS = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")


def positive_steps(text: str) -> int:
    value = int(float(text))
    if value < 1 or value != float(text):
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def timed(argv: list[str], env: dict[str, str]) -> float:
    """Wall seconds of the process ``argv`` from start to exit; raises if it fails."""
    start = time.perf_counter()
    result = subprocess.run(argv, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{result.stderr[-2000:]}")
    return seconds


def child_env(cache: str | Path) -> dict[str, str]:
    """This environment with ``GPBPPO_COMPILATION_CACHE=cache`` and no JAX cache variables."""
    env = {k: v for k, v in os.environ.items() if k not in _JAX_CACHE_VARS}
    env["GPBPPO_COMPILATION_CACHE"] = str(cache)
    return env


def ours(env_id: str, steps: int, out: Path, cache: str | Path) -> float:
    argv = [sys.executable, "-m", "gpbppo.cli", "train", "--env", env_id, "--steps", str(steps)]
    seconds = timed([*argv, "--quiet", "--out", str(out)], child_env(cache))
    if not (out / "run.json").is_file():
        raise RuntimeError(f"{out} has no run.json")
    return seconds


def peer_code(env_id: str | None, steps: int, threads: int | None) -> str:
    """The peer's process: import it (and torch), set its threads, train ``steps`` steps."""
    lines = [f"import sys; sys.path.insert(0, {str(PEERS)!r})", "import torch, torch_ppo"]
    if threads:
        lines.append(f"torch.set_num_threads({threads})")
    if env_id is not None:
        lines.append(f"torch_ppo.train({env_id!r}, {steps})")
    return "\n".join(lines)


def peer(env_id: str | None, steps: int, threads: int | None) -> float:
    """Wall seconds of the peer's whole process (``env_id`` None: imports only)."""
    return timed([sys.executable, "-c", peer_code(env_id, steps, threads)], child_env("0"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", nargs="+", type=positive_steps, default=[200_000, 2_000_000])
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument(
        "--torch-threads", type=int, default=None, help="torch.set_num_threads in the peer"
    )
    parser.add_argument("--off", action="store_true", help="also time our run with no cache")
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch peer")
    args = parser.parse_args()
    with_peer = not args.no_torch and torch_available()
    print(machine())
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if not args.no_torch and not with_peer:
        print("torch not installed (pip install torch==2.13.0): our processes only")
    if with_peer:
        imports = peer(None, 0, args.torch_threads)
        print(f"peer start-up (python, torch, torch_ppo and gpbppo.ppo imports): {imports:.1f}s")
    for steps in args.steps:
        with tempfile.TemporaryDirectory(prefix="gpbppo-whole-process-") as tmp:
            tmp = Path(tmp)
            times = {"cold": ours(args.env, steps, tmp / "cold", tmp / "cache")}
            entries = sum(1 for p in (tmp / "cache").iterdir() if p.name.endswith("-cache"))
            times["warm"] = ours(args.env, steps, tmp / "warm", tmp / "cache")
            if args.off:
                times["off"] = ours(args.env, steps, tmp / "off", "0")
        if with_peer:
            times["peer"] = peer(args.env, steps, args.torch_threads)
        cells = ", ".join(f"{name} {seconds:.1f}s" for name, seconds in times.items())
        print(f"{args.env}, {steps:,} steps: {cells} ({entries} programs cached)")
        if with_peer:
            ratios = ", ".join(
                f"{name} {times['peer'] / times[name]:.2f}x" for name in times if name != "peer"
            )
            print(f"  peer / ours (above 1: ours faster): {ratios}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
