"""GPB PPO on four MO-Gymnasium environments: train, then evaluate with MORL-Baselines' protocol
against a uniformly random policy under the same protocol.

    python scripts/mo_learning.py --out docs/results/mo-gymnasium [--only minecart-v0]

Trains each environment's run into ``runs/mo/<env>`` (skipped if finished: a rerun only
evaluates), evaluates both policies at 100 equally spaced weights x 5 greedy episodes, and
writes ``results.json`` and ``report.md`` (HV, EUM over 50 equally spaced weights, their
fractions of the known front where MO-Gymnasium gives a ceiling, and the random policy's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gpbppo.evaluation.mo import (
    equally_spaced_weights,
    evaluate_agent,
    evaluate_front,
    known_front,
    reference_point,
)
from gpbppo.policy import load_policy
from gpbppo.ppo import PPOConfig
from gpbppo.training import train

# (config overrides, evaluation gamma): Table A.1 otherwise
RUNS = {
    "deep-sea-treasure-v0": (dict(total_steps=200_000, learning_rate=1e-3, gamma=0.99), 0.99),
    "resource-gathering-v0": (dict(total_steps=500_000, learning_rate=1e-3, gamma=0.99), 0.99),
    "four-room-v0": (dict(total_steps=1_000_000, learning_rate=1e-3, gamma=0.99), 0.99),
    # Minecart: with Dirichlet(1) preferences (and with the 0.1 grid at lr 3e-4) every
    # preference collapsed to driving straight back to base (fuel only); the 0.1 grid (which
    # includes zero fuel weight), a strong entropy bonus and lr 1e-4 learn to mine
    "minecart-v0": (
        dict(
            total_steps=5_000_000,
            learning_rate=1e-4,
            gamma=0.98,
            ent_coef=0.1,
            sampling="0.1",
        ),
        0.98,
    ),
}
FRONT_WEIGHTS, EUM_WEIGHTS, EPISODES = 100, 50, 5


class RandomAgent:
    """Uniformly random actions, with MORL-Baselines' ``eval(obs, w)`` interface."""

    def __init__(self, num_actions: int, seed: int):
        self.num_actions = num_actions
        self.rng = np.random.default_rng(seed)

    def eval(self, obs, w) -> int:
        return int(self.rng.integers(self.num_actions))


def evaluate(env_id: str, policy, gamma: float) -> dict:
    k = policy.num_objectives
    weights = equally_spaced_weights(k, FRONT_WEIGHTS)
    eum = equally_spaced_weights(k, EUM_WEIGHTS)
    front, reference = known_front(env_id, gamma), reference_point(env_id)
    ours = evaluate_front(policy, weights, EPISODES, gamma, seed=0, progress=False)
    rand = evaluate_agent(
        RandomAgent(policy.env.num_actions, 0), env_id, weights, EPISODES, gamma, 0, False
    )
    return {
        "gpbppo": ours.metrics(reference, front, eum),
        "random": rand.metrics(reference, front, eum),
        "eval_s": ours.wall_s,
        "reference_point": reference.tolist(),
        "gamma": gamma,
    }


def report(results: dict) -> str:
    lines = [
        "# GPB PPO on MO-Gymnasium environments",
        "",
        f"Command: `python scripts/mo_learning.py {' '.join(sys.argv[1:])}` (2 CPU cores).",
        "",
        f"Protocol (MORL-Baselines'): greedy episodes at {FRONT_WEIGHTS} equally spaced "
        f"weights, {EPISODES} each, on MO-Gymnasium's environment; front = mean discounted "
        f"return per weight; HV above the reference point; EUM over {EUM_WEIGHTS} equally "
        "spaced weights. `/ front`: fraction of the true Pareto front's value (Deep Sea "
        "Treasure, whose front MO-Gymnasium gives exactly; its fronts of Resource Gathering "
        "and Minecart are no ceilings, see docs/mo-gymnasium.md). Random: a uniformly random "
        "policy under the same protocol.",
        "",
        "| environment | rollout | steps | train s | gamma | ref. point | HV | HV / front |"
        " EUM | EUM / front | random HV | random EUM |",
        "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]

    def frac(metrics, name):
        return f"{metrics[name]:.3f}" if name in metrics else "-"

    for env_id, r in results.items():
        ours, rand = r["gpbppo"], r["random"]
        lines.append(
            f"| {env_id} | {r['rollout']} | {r['steps']:,} | {r['train_s']:.0f} | {r['gamma']} | "
            f"{r['reference_point']} | {ours['eval/hypervolume']:.3f} | "
            f"{frac(ours, 'eval/hypervolume_fraction')} | {ours['eval/eum']:.3f} | "
            f"{frac(ours, 'eval/eum_fraction')} | {rand['eval/hypervolume']:.3f} | "
            f"{rand['eval/eum']:.3f} |"
        )
    lines.append("")
    for env_id, r in results.items():
        lines.append(f"- {env_id}: config overrides {r['config']}")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/results/mo-gymnasium")
    parser.add_argument("--runs", default="runs/mo")
    parser.add_argument("--only", nargs="*", default=None, help="environment ids to (re)run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    file = out / "results.json"
    results = json.loads(file.read_text()) if file.exists() else {}
    for env_id, (overrides, gamma) in RUNS.items():
        if args.only is not None and env_id not in args.only:
            continue
        config = PPOConfig(env_id=env_id, **overrides)
        run = Path(args.runs) / env_id
        try:
            done = load_policy(run).meta["update"]
        except ValueError:
            train(config, seed=args.seed, out=run)
        else:
            if done < config.num_updates:
                train(None, out=run, resume=True)
        policy = load_policy(run)
        if policy.config != config:
            raise SystemExit(f"{run} was trained with another config; move it away to retrain")
        # the training time from the run's own metrics (steps / its last steps-per-second)
        last = json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])
        train_s = last["step"] / last["charts/SPS"]
        r = evaluate(env_id, policy, gamma)
        r.update(
            steps=config.total_steps,
            train_s=train_s,
            rollout=policy.env_kind.rollout,
            config=overrides,
        )
        results[env_id] = r
        print(env_id, json.dumps({k: round(v, 4) for k, v in r["gpbppo"].items()}))
        file.write_text(json.dumps(results, indent=2))
        (out / "report.md").write_text(report(results))


if __name__ == "__main__":
    main()
