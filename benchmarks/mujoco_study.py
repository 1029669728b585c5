"""GPB PPO on MO-Gymnasium's MuJoCo benchmarks, beside MORL-Baselines' published anchors.

    python benchmarks/mujoco_study.py --out docs/results/mujoco [--seeds 3] [--envs ...]

Trains ``--seeds`` runs of the ``mujoco`` preset (gpbppo.presets: CleanRL's
ppo_continuous_action settings) on each environment into ``RUNS/<env>/seed<i>``, resuming a
run that was cut short and skipping one that finished; evaluates every run with
MORL-Baselines' protocol (docs/spec.md Appendix A: 100 equally spaced weights x 5 greedy
episodes, discounted front at gamma 0.99, hypervolume above [-100, -100], EUM over 50 equally
spaced weights); and writes into ``OUT``:

- ``results.json``: per run the config, training steps and wall-clock, evaluation seconds,
  the metrics and the front per weight (everything the report and figures are drawn from);
- ``report.md``: per environment the mean and std over seeds of HV and EUM, training
  wall-clock, HV per wall-clock hour of training, beside the anchors of issue 19;
- ``front_<env>.png``: every seed's discounted front.

The default ids are the v4 ones because the anchors are v4 numbers (v5's halfcheetah energy
term is unscaled, ten times v4's: the two do not compare); ``--envs mo-halfcheetah-v5
mo-hopper-2obj-v5`` runs the current versions. ``--set FIELD=VALUE`` changes the preset
(e.g. ``--set total_steps=4096`` for a smoke run); the hyperparameters in use are in the
report. Wall-clock figures are this machine's: the report names it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_average, machine  # noqa: E402

from gpbppo.cli.fields import parse_overrides
from gpbppo.evaluation.mo import equally_spaced_preferences, evaluate_front
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.training import train

PRESET = "mujoco"
ENVS = ("mo-halfcheetah-v4", "mo-hopper-2d-v4")
REFERENCE_POINT = (-100.0, -100.0)
GAMMA, WEIGHTS, EPISODES, EUM_WEIGHTS = 0.99, 100, 5, 50

# MORL-Baselines' openrlbenchmark runs (2023), read from their plots (about +-5%), 10 seeds,
# under the protocol above: (env id, algorithm, steps, HV, EUM, wall-clock minutes per run)
ANCHORS = (
    ("mo-halfcheetah-v4", "GPI-LS", 200_000, 53_000, 290, 720),
    ("mo-halfcheetah-v4", "CAPQL", 200_000, 38_500, 165, 350),
    ("mo-halfcheetah-v4", "PGMORL", 400_000, 10_000, 0, 460),
    ("mo-hopper-2d-v4", "GPI-PD", 200_000, 107_000, 215, 970),
    ("mo-hopper-2d-v4", "CAPQL", 200_000, 79_000, 175, 320),
)


def run_one(
    env_id: str, seed: int, run_dir: Path, overrides: dict, previous: dict, line: str
) -> dict:
    """Train (or resume, or keep) one run; evaluate it. Its row of ``results.json``;
    ``line``: the machine and its load now (``machine_line``), kept in the row of the
    invocation that trained the run (a later one that only evaluates it keeps the earlier
    line beside the training wall-clock)."""
    config = PPOConfig.from_preset(PRESET, env_id=env_id, **overrides)
    train_s = previous.get("train_s", 0.0)
    trained_on = previous.get("machine", "not recorded")
    try:
        done = load_policy(run_dir).meta["update"]
    except ValueError:  # no run there yet (CheckpointError is a ValueError)
        done = None
    if done is None or done < config.num_updates:
        start = time.perf_counter()
        if done is None:
            train(config, seed=seed, out=run_dir, progress=False)
        else:
            train(None, out=run_dir, resume=True, progress=False)
        train_s += time.perf_counter() - start
        trained_on = line
    policy = load_policy(run_dir)
    if policy.config != config:
        raise SystemExit(f"{run_dir} was trained with another config; move it away to retrain")
    preferences = equally_spaced_preferences(policy.num_objectives, WEIGHTS)
    front = evaluate_front(policy, preferences, EPISODES, GAMMA, seed=0, progress=False)
    eum_preferences = equally_spaced_preferences(policy.num_objectives, EUM_WEIGHTS)
    metrics = front.metrics(np.asarray(REFERENCE_POINT), eum_preferences=eum_preferences)
    return {
        "env_id": env_id,
        "seed": seed,
        "run": str(run_dir),
        "steps": config.total_steps,
        "train_s": train_s,  # measured here; 0 for a run finished before this script saw it
        "machine": trained_on,
        "eval_s": front.wall_s,
        "metrics": metrics,
        "front": front.table(),
        "config": config.to_dict(),
    }


def _mean_std(values) -> str:
    values = np.asarray(values, float)
    return f"{values.mean():,.1f} ± {values.std(ddof=1) if len(values) > 1 else 0.0:,.1f}"


def results_table(results: list[dict], label: str) -> list[str]:
    """The report's table: per environment, the runs' mean ± std of HV, EUM, training
    wall-clock and HV per hour as ``label``'s row, then the anchors' rows for that id (and a
    line saying so where a v5 id has none). Shared with ``peer_capql.py``."""
    lines = [
        "| env | algorithm | seeds | steps | HV | EUM | wall-clock min | HV per hour |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    envs = list(dict.fromkeys(row["env_id"] for row in results))
    for env_id in envs:
        rows = [row for row in results if row["env_id"] == env_id]
        hv = [row["metrics"]["eval/hypervolume"] for row in rows]
        eum = [row["metrics"]["eval/eum"] for row in rows]
        minutes = [row["train_s"] / 60 for row in rows]
        per_hour = [h / (m / 60) for h, m in zip(hv, minutes, strict=True) if m > 0]
        lines.append(
            f"| {env_id} | {label} | {len(rows)} | {rows[0]['steps']:,} | "
            f"{_mean_std(hv)} | {_mean_std(eum)} | {_mean_std(minutes)} | "
            f"{_mean_std(per_hour) if per_hour else '-'} |"
        )
        for anchor_env, algorithm, steps, a_hv, a_eum, a_minutes in ANCHORS:
            if anchor_env == env_id:
                lines.append(
                    f"| {env_id} | {algorithm} (anchor) | 10 | {steps:,} | ~{a_hv:,} | "
                    f"~{a_eum} | ~{a_minutes} | ~{a_hv / (a_minutes / 60):,.0f} |"
                )
    if any(not env_id.endswith("-v4") for env_id in envs):
        lines += ["", "The anchors are v4 numbers; v5 rows have none beside them."]
    return lines


def machine_line() -> str:
    """The machine and its load averages (1, 5, 15 min), for the report and each row."""
    return f"{machine()}; load average {load_average()}"


def report(results: list[dict], command: str) -> str:
    """``report.md`` from the rows of ``results.json``."""
    trained_on = list(dict.fromkeys(row.get("machine", "not recorded") for row in results))
    lines = [
        "# GPB PPO on MO-Gymnasium's MuJoCo environments",
        "",
        f"Command: `{command}`.",
        "",
        "Machine and load averages (1, 5, 15 min) when each run began training: "
        + "; ".join(trained_on)
        + ".",
        "",
        f"Protocol (MORL-Baselines'): greedy episodes at {WEIGHTS} equally spaced weights, "
        f"{EPISODES} each; front = mean discounted return (gamma {GAMMA}) per weight; "
        f"hypervolume above {list(REFERENCE_POINT)}; EUM over {EUM_WEIGHTS} equally spaced "
        "weights. Ours: mean ± std over seeds. Anchors: MORL-Baselines' openrlbenchmark runs "
        "(2023, 10 seeds, v4 environments, read from plots, about ±5%). Steps are environment "
        "steps; wall-clock is per run, ours on this machine, theirs on theirs.",
        "",
    ]
    lines += results_table(results, "GPB PPO (ours)")
    config = results[0]["config"]
    keys = ("num_envs", "num_steps", "num_epochs", "num_minibatches", "learning_rate")
    keys += ("gamma", "gae_lambda", "clip_eps", "ent_coef", "mlp_features", "head_features")
    settings = ", ".join(f"{k} {config[k]}" for k in keys)
    lines += ["", f"Settings (the `{PRESET}` preset with the command's `--set`): {settings}."]
    envs = dict.fromkeys(row["env_id"] for row in results)
    lines += ["", "Fronts: " + ", ".join(f"`front_{env}.png`" for env in envs) + "."]
    return "\n".join(lines) + "\n"


def draw_fronts(results: list[dict], out: Path) -> list[Path]:
    """One figure per environment: every seed's discounted front (objective 1 vs 2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for env_id in dict.fromkeys(row["env_id"] for row in results):
        fig, ax = plt.subplots(figsize=(5, 4))
        for row in (r for r in results if r["env_id"] == env_id):
            points = np.array([p["discounted_return"] for p in row["front"]])
            ax.scatter(points[:, 0], points[:, 1], s=10, label=f"seed {row['seed']}")
        ax.set(xlabel="objective 1 (discounted)", ylabel="objective 2 (discounted)")
        ax.set_title(f"GPB PPO on {env_id}")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"front_{env_id}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/results/mujoco")
    parser.add_argument("--runs", default="runs/mujoco")
    parser.add_argument("--envs", nargs="+", default=list(ENVS))
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 per environment")
    parser.add_argument("--set", action="append", default=None, metavar="FIELD=VALUE")
    args = parser.parse_args(argv)
    overrides = parse_overrides(args.set)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    file = out / "results.json"
    rows = json.loads(file.read_text()) if file.exists() else []
    stored = {(row["env_id"], row["seed"]): row for row in rows}  # earlier invocations' runs
    results = []
    for env_id in args.envs:
        for seed in range(args.seeds):
            run_dir = Path(args.runs) / env_id / f"seed{seed}"
            previous = stored.get((env_id, seed), {})
            row = run_one(env_id, seed, run_dir, overrides, previous, machine_line())
            results.append(row)
            stored[(env_id, seed)] = row
            print(env_id, seed, json.dumps({k: round(v, 2) for k, v in row["metrics"].items()}))
            file.write_text(json.dumps(list(stored.values()), indent=1))
    given = sys.argv[1:] if argv is None else argv
    command = " ".join(["python benchmarks/mujoco_study.py", *given])
    (out / "report.md").write_text(report(results, command))
    draw_fronts(results, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
