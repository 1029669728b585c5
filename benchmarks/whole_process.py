"""Whole-process training time: ``gpbppo train`` end to end against the PyTorch peer's whole
process on the same work, with JAX's persistent compilation cache cold and warm (issue 17).

Usage: python benchmarks/whole_process.py [--steps 2e5 2e6] [--env gather-2obj]
           [--torch-threads N] [--off] [--no-torch] [--breakdown]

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

With ``--breakdown``, one more warm process runs instrumented (``python whole_process.py
--instrumented train ...``: the same command, timed from inside) and its wall and CPU seconds
are printed by phase: imports and argument parsing, building the trainer and ``PPO.init``,
the first chunk of updates split into JAX's tracing, lowering and compile-or-cache-load
timers and the running that is left, the other chunks, the checkpoint and ``run.json``
writes, and the interpreter's start and exit (the rest of the outside wall time). What the
process spends before its first update runs is the sum of the first phases.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# ``common`` (JAX) is imported in ``main``: the instrumented child times its own imports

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


def train_args(env_id: str, steps: int, out: Path) -> list[str]:
    """``gpbppo``'s arguments for the measured run: the thesis' settings, the reference's work."""
    argv = ["train", "--preset", "thesis", "--env", env_id, "--steps", str(steps)]
    return [*argv, "--quiet", "--out", str(out)]


def ours(env_id: str, steps: int, out: Path, cache: str | Path) -> float:
    argv = [sys.executable, "-m", "gpbppo.cli", *train_args(env_id, steps, out)]
    seconds = timed(argv, child_env(cache))
    if not (out / "run.json").is_file():
        raise RuntimeError(f"{out} has no run.json")
    return seconds


# ------------------------------------------------------------------------ the breakdown
def instrumented(argv: list[str]) -> int:
    """Run ``gpbppo ARGV`` (a ``train`` command) in this process, timing its phases from
    inside; print them as one JSON line last. Wraps the trainer's ``init`` and ``run`` and
    the run directory's writes, and listens to JAX's compile timers (``jax.monitoring``)."""
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    marks: dict[str, tuple[float, float]] = {}
    spans: dict[str, list[tuple[float, float, float, float]]] = {}  # name -> (t0, t1, c0, c1)
    timers: list[tuple[float, str, float]] = []  # (when it ended, JAX event, seconds)

    def now() -> tuple[float, float]:
        return time.perf_counter() - start_wall, time.process_time() - start_cpu

    def timing(owner, name: str, label: str) -> None:
        inner = getattr(owner, name)

        def timed_call(*args, **kwargs):
            import jax

            t0, c0 = now()
            out = jax.block_until_ready(inner(*args, **kwargs))
            t1, c1 = now()
            spans.setdefault(label, []).append((t0, t1, c0, c1))
            return out

        setattr(owner, name, timed_call)

    import gpbppo.cli.train as cli_train
    from gpbppo.cli import main as cli_main

    command = cli_train.cmd_train

    def cmd_train(args):
        marks["command starts"] = now()
        import jax.monitoring

        import gpbppo.training as training
        from gpbppo.ppo.train import PPO

        jax.monitoring.register_event_duration_secs_listener(
            lambda event, seconds, **kw: timers.append((now()[0], event, seconds))
        )
        marks["imports done"] = now()
        timing(training, "make_trainer", "trainer")
        timing(PPO, "init", "init")
        timing(PPO, "run", "chunks")
        timing(training, "save_run_checkpoint", "writes")
        timing(training, "write_run_file", "writes")
        return command(args)

    cli_train.cmd_train = cmd_train  # read when the parser is built, inside main
    status = cli_main(argv)
    marks["command ends"] = now()
    print(json.dumps({"marks": marks, "spans": spans, "timers": timers}))
    return status


JAX_TIMERS = {
    "tracing": "/jax/core/compile/jaxpr_trace_duration",
    "lowering": "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "compile or cache load": "/jax/core/compile/backend_compile_duration",
}


def breakdown(
    env_id: str, steps: int, out: Path, cache: Path
) -> list[tuple[str, float, float | None]]:
    """``(phase, wall s, CPU s)`` of one instrumented ``gpbppo train`` process (CPU None where
    only the wall time is known)."""
    argv = [sys.executable, __file__, "--instrumented", *train_args(env_id, steps, out)]
    start = time.perf_counter()
    result = subprocess.run(argv, env=child_env(cache), capture_output=True, text=True)
    total = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{result.stderr[-2000:]}")
    report = json.loads(result.stdout.strip().splitlines()[-1])
    marks, spans, timers = report["marks"], report["spans"], report["timers"]

    def span(label):  # (wall, CPU) summed over a wrapped function's calls
        calls = spans.get(label, [])
        return sum(t1 - t0 for t0, t1, _, _ in calls), sum(c1 - c0 for _, _, c0, c1 in calls)

    def between(a, b):
        return marks[b][0] - marks[a][0], marks[b][1] - marks[a][1]

    first = spans["chunks"][0]
    in_first = {
        name: sum(s for when, event, s in timers if event == key and first[0] <= when <= first[1])
        for name, key in JAX_TIMERS.items()
    }
    rows = [("imports and argument parsing", *marks["command starts"])]
    rows.append(("imports left in the command", *between("command starts", "imports done")))
    for label, name in (("trainer", "building the trainer"), ("init", "PPO.init")):
        rows.append((name, *span(label)))
    for name, seconds in in_first.items():
        rows.append((f"first chunk: {name} (JAX's timer)", seconds, None))
    first_wall = first[1] - first[0]
    rows.append(("first chunk: running (the rest)", first_wall - sum(in_first.values()), None))
    chunks_wall, chunks_cpu = span("chunks")
    others = len(spans["chunks"]) - 1
    rows.append(
        (f"other chunks ({others})", chunks_wall - first_wall, chunks_cpu - (first[3] - first[2]))
    )
    rows.append((f"checkpoint and run.json writes ({len(spans['writes'])})", *span("writes")))
    inside = marks["command ends"][0]
    accounted = sum(wall for _, wall, _ in rows)
    rows.append(("the rest of the command (metrics rows, checks, logs)", inside - accounted, None))
    rows.append(("interpreter start and exit (outside minus inside)", total - inside, None))
    rows.append(("whole process", total, None))
    return rows


def peer_code(env_id: str | None, steps: int, threads: int | None) -> str:
    """The peer's process: import it (and torch), set its threads, train ``steps`` steps."""
    from common import PEERS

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
    if sys.argv[1:2] == ["--instrumented"]:  # the child of --breakdown
        sys.exit(instrumented(sys.argv[2:]))
    from common import load_average, machine, torch_available

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", nargs="+", type=positive_steps, default=[200_000, 2_000_000])
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument(
        "--torch-threads", type=int, default=None, help="torch.set_num_threads in the peer"
    )
    parser.add_argument("--off", action="store_true", help="also time our run with no cache")
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch peer")
    parser.add_argument(
        "--breakdown", action="store_true", help="also time one warm process's phases"
    )
    args = parser.parse_args()
    with_peer = not args.no_torch and torch_available()
    print(machine())
    print(f"load average before: {load_average()}")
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
            if args.breakdown:
                phases = breakdown(args.env, steps, tmp / "phases", tmp / "cache")
            if args.off:
                times["off"] = ours(args.env, steps, tmp / "off", "0")
        if with_peer:
            times["peer"] = peer(args.env, steps, args.torch_threads)
        cells = ", ".join(f"{name} {seconds:.1f}s" for name, seconds in times.items())
        print(f"{args.env}, {steps:,} steps: {cells} ({entries} programs cached)")
        if args.breakdown:
            print("  a warm process by phase (wall s, CPU s where measured):")
            for name, wall, cpu in phases:
                print(f"    {wall:7.2f} {'' if cpu is None else f'{cpu:7.2f}':>7}  {name}")
        if with_peer:
            ratios = ", ".join(
                f"{name} {times['peer'] / times[name]:.2f}x" for name in times if name != "peer"
            )
            print(f"  peer / ours (above 1: ours faster): {ratios}")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
