"""GPB PPO against MORL-Baselines' Envelope Q-learning (Yang et al. 2019) under one protocol.

Both agents train on an MO-Gymnasium environment for a number of environment steps, then are
evaluated by the same function (``gpbppo.evaluation.mo``, MORL-Baselines' protocol): greedy
episodes at 100 equally spaced weights (5 episodes each), the mean discounted return vector
per weight as the front, its hypervolume above a stated reference point and its expected
utility over 50 equally spaced weights; on Deep Sea Treasure also as fractions of the true
front's. Wall-clock is the training time (the evaluation is timed apart).

Envelope runs with the hyperparameters of MORL-Baselines' own Envelope example (minecart),
with ``gamma`` set to the evaluation's; GPB PPO with Table A.1's, ``lr 1e-3`` and the same
``gamma``. Needs MORL-Baselines (``pip install torch==2.13.0``, then ``pip install --no-deps
morl-baselines==1.3.0 && pip install wandb``).

    python benchmarks/peer_envelope.py --out docs/results/peer-envelope

Prints one line per (environment, agent, steps) and the HV ratio and wall-clock ratio of GPB
PPO against Envelope at equal steps; writes ``results.json`` and ``report.md`` under --out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from gpbppo.evaluation.mo import (  # noqa: E402
    equally_spaced_weights,
    evaluate_agent,
    evaluate_front,
    known_front,
    reference_point,
)

FRONT_WEIGHTS, EUM_WEIGHTS, EPISODES = 100, 50, 5


def envelope_agent(env_id: str, gamma: float, seed: int, steps: int):
    import mo_gymnasium
    import torch
    from morl_baselines.multi_policy.envelope.envelope import Envelope

    torch.manual_seed(seed)
    env = mo_gymnasium.make(env_id)
    agent = Envelope(
        env,
        max_grad_norm=0.1,
        learning_rate=3e-4,
        gamma=gamma,
        batch_size=64,
        net_arch=[256, 256, 256, 256],
        buffer_size=int(2e6),
        initial_epsilon=1.0,
        final_epsilon=0.05,
        epsilon_decay_steps=steps // 2,
        initial_homotopy_lambda=0.0,
        final_homotopy_lambda=1.0,
        homotopy_decay_steps=steps // 10,
        learning_starts=100,
        envelope=True,
        gradient_updates=1,
        target_net_update_freq=1000,
        tau=1,
        log=False,
        seed=seed,
        device="cpu",
    )
    return agent


def run_envelope(env_id: str, steps: int, gamma: float, seed: int):
    agent = envelope_agent(env_id, gamma, seed, steps)
    start = time.perf_counter()
    agent.train(total_timesteps=steps, eval_env=None, ref_point=None)
    wall = time.perf_counter() - start
    weights = equally_spaced_weights(agent.reward_dim, FRONT_WEIGHTS)
    front = evaluate_agent(agent, env_id, weights, EPISODES, gamma, seed, progress=False)
    return front, wall


def run_gpbppo(env_id: str, steps: int, gamma: float, seed: int):
    from gpbppo.ppo import PPOConfig
    from gpbppo.training import train

    config = PPOConfig(env_id=env_id, total_steps=steps, learning_rate=1e-3, gamma=gamma)
    start = time.perf_counter()
    policy = train(config, seed=seed, progress=False)
    wall = time.perf_counter() - start
    weights = equally_spaced_weights(policy.num_objectives, FRONT_WEIGHTS)
    front = evaluate_front(policy, weights, EPISODES, gamma, seed, progress=False)
    return front, wall


def row(env_id, agent, steps, front, wall, gamma):
    k = front.weights.shape[1]
    metrics = front.metrics(
        reference_point(env_id), known_front(env_id, gamma), equally_spaced_weights(k, EUM_WEIGHTS)
    )
    return {
        "env_id": env_id,
        "agent": agent,
        "steps": steps,
        "train_s": wall,
        "eval_s": front.wall_s,
        **metrics,
    }


def report(rows: list[dict], args, line: str) -> str:
    out = [
        "# GPB PPO vs Envelope Q-learning (MORL-Baselines 1.3.0)",
        "",
        f"Command: `python benchmarks/peer_envelope.py {' '.join(sys.argv[1:])}`",
        "",
        f"Machine: {line}. Seed {args.seed}, one run per cell.",
        "",
        f"Protocol: greedy episodes at {FRONT_WEIGHTS} equally spaced weights ({EPISODES} "
        f"each) on MO-Gymnasium's environment; the front is the mean discounted return per "
        f"weight (gamma {args.gamma}); hypervolume above the reference point; EUM over "
        f"{EUM_WEIGHTS} equally spaced weights. Fractions are of the true Pareto front's "
        "(Deep Sea Treasure). Train = wall-clock seconds of training on 2 CPU cores.",
        "",
        "| environment | agent | steps | train s | HV | HV / front | EUM | EUM / front |"
        " cardinality |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:

        def frac(name, r=r):
            return f"{r[name]:.3f}" if name in r else "-"

        out.append(
            f"| {r['env_id']} | {r['agent']} | {r['steps']:,} | {r['train_s']:.0f} | "
            f"{r['eval/hypervolume']:.3f} | {frac('eval/hypervolume_fraction')} | "
            f"{r['eval/eum']:.3f} | {frac('eval/eum_fraction')} | "
            f"{int(r['eval/cardinality'])} |"
        )
    refs = {r["env_id"]: reference_point(r["env_id"]).tolist() for r in rows}
    out += ["", "Reference points: " + "; ".join(f"{k} {v}" for k, v in refs.items()), ""]
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--envs", nargs="+", default=["deep-sea-treasure-v0", "resource-gathering-v0"]
    )
    parser.add_argument("--steps", type=int, default=100_000, help="both agents' budget")
    parser.add_argument(
        "--ours-steps", type=int, nargs="*", default=[500_000], help="extra GPB PPO budgets"
    )
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    line = machine()
    print(line)
    rows = []
    for env_id in args.envs:
        runs = [("Envelope", args.steps, run_envelope), ("GPB PPO", args.steps, run_gpbppo)]
        runs += [("GPB PPO", s, run_gpbppo) for s in args.ours_steps]
        for agent, steps, fn in runs:
            front, wall = fn(env_id, steps, args.gamma, args.seed)
            r = row(env_id, agent, steps, front, wall, args.gamma)
            rows.append(r)
            print(
                f"{env_id} {agent} {steps:,} steps: train {wall:.0f} s, "
                f"HV {r['eval/hypervolume']:.3f}, EUM {r['eval/eum']:.3f}"
            )
        envelope, ours = rows[-len(runs)], rows[-len(runs) + 1]
        print(
            f"{env_id} at {args.steps:,} steps: GPB PPO / Envelope HV ratio "
            f"{ours['eval/hypervolume'] / max(envelope['eval/hypervolume'], 1e-12):.3f}, "
            f"wall-clock ratio {ours['train_s'] / envelope['train_s']:.3f}"
        )
        if args.out:  # after each environment, so a long run keeps what it measured
            folder = Path(args.out)
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "results.json").write_text(json.dumps(rows, indent=2))
            (folder / "report.md").write_text(report(rows, args, line))


if __name__ == "__main__":
    main()
