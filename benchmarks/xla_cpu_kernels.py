"""Training throughput under XLA:CPU's kernel choices: env steps/s of GPB PPO with the thesis'
network and the ``aligned`` preset's, each compiled with XLA's own CPU kernels and with the
dots handed to YNNPACK (XNNPACK's successor, bundled with jaxlib:
``--xla_cpu_experimental_ynn_fusion_type=dot``; other libraries and fusion types by ``--sides``),
the ratio of each to XLA's own in the same invocation, and how far the network's outputs move
between them.

Usage: python benchmarks/xla_cpu_kernels.py [--env gather-2obj gather-3obj]
           [--presets thesis aligned] [--updates 8] [--repeats 3] [--rounds 2]
           [--sides xla ynn=dot xnn=dot ...]

Why: XLA reads its flags when the backend starts, so each flag set runs in a fresh child
process; the children alternate for ``--rounds`` rounds and each figure is the best over
rounds of the best of ``--repeats`` timed calls of ``--updates`` updates (compilation
excluded), so a burst of load on a shared machine does not favour one side. Each child also
prints the initial network's logits and values on the same observations, and the largest
difference from the first flag set's is reported: the kernels differ, the function must not.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

XLA = "xla"  # XLA's own kernels: no library fusion


def side_flags(side: str) -> str:
    """``"xla"`` -> no flag; ``"LIB=TYPES"`` (``ynn=dot,eltwise``, ``xnn=dot``, ``onednn=dot``)
    -> ``--xla_cpu_experimental_LIB_fusion_type=TYPES``."""
    if side == XLA:
        return ""
    library, sep, types = side.partition("=")
    if not sep or not types:
        raise SystemExit(f"a side is 'xla' or LIB=TYPES (ynn=dot,eltwise), got {side!r}")
    return f"--xla_cpu_experimental_{library}_fusion_type={types}"


def child(envs: list[str], presets: list[str], updates: int, repeats: int) -> None:
    """Measure in this process (its XLA_FLAGS already set) and print one JSON line."""
    import jax
    import numpy as np
    from common import training_throughput

    from gpbppo.ppo import PPO, PPOConfig

    out = {}
    for env_id in envs:
        for preset in presets:
            config = PPOConfig.from_preset(preset, env_id=env_id)
            sps, _, flops = training_throughput(config, updates, repeats)
            ppo = PPO.create(config)
            runner = ppo.init(jax.random.PRNGKey(0))
            obs, prefs = runner.obs, runner.preference
            logits, values = ppo.network.apply(runner.params, obs, prefs)
            out[f"{env_id} {preset}"] = {
                "sps": sps,
                "flops": flops,
                "outputs": np.concatenate([np.ravel(logits), np.ravel(values)]).tolist(),
            }
    print("RESULT " + json.dumps(out), flush=True)


def run_child(side: str, args) -> dict:
    flags = side_flags(side)
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join(f for f in (env.get("XLA_FLAGS", ""), flags) if f).strip()
    command = [sys.executable, __file__, "--child", "--env", *args.env, "--presets"]
    command += [*args.presets, "--updates", str(args.updates), "--repeats", str(args.repeats)]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, check=False, cwd=Path(__file__).parent
    )
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode or not lines:
        raise SystemExit(f"child with XLA_FLAGS={flags!r} failed:\n{done.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--presets", nargs="+", default=["thesis", "aligned"])
    parser.add_argument("--updates", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument(
        "--sides",
        nargs="+",
        default=[XLA, "ynn=dot"],
        help="the kernel choices to compare: 'xla' (XLA's own) or LIB=TYPES, a library's "
        "fusion types (--xla_cpu_experimental_LIB_fusion_type); the first is the base of the "
        "ratios (default: xla ynn=dot; YNNPACK's eltwise and reduce fusions fail on the "
        "training program's layouts in jax 0.10.2)",
    )
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.env, args.presets, args.updates, args.repeats)
        return

    import numpy as np
    from common import load_average, machine

    print(machine())
    print(f"load before: {load_average()}")
    best: dict[str, dict] = {}
    for round_ in range(args.rounds):
        for side in args.sides:
            result = run_child(side, args)
            for key, figures in result.items():
                print(
                    f"round {round_ + 1} [{side}] {key}: {figures['sps']:,.0f} steps/s",
                    flush=True,
                )
                kept = best.setdefault(side, {}).get(key)
                if kept is None or figures["sps"] > kept["sps"]:
                    best[side][key] = figures
    base = args.sides[0]
    for key in best[base]:
        reference = np.asarray(best[base][key]["outputs"])
        print(f"{key} ({best[base][key]['flops'] / 1e6:.1f} MFLOP/step):")
        for side in args.sides:
            figures = best[side][key]
            moved = np.abs(np.asarray(figures["outputs"]) - reference).max()
            print(
                f"  [{side}] {figures['sps']:,.0f} steps/s, "
                f"{figures['sps'] / best[base][key]['sps']:.2f}x; outputs within {moved:.1e}"
            )
    print(f"load after: {load_average()}")


if __name__ == "__main__":
    main()
