"""MORL-Baselines' CAPQL (Lu et al., ICLR 2023) on MuJoCo, under our MuJoCo study's protocol.

    python benchmarks/peer_capql.py --out docs/results/peer-capql [--steps 20000] [--seeds 3]

Trains ``--seeds`` runs (seeds 0 .. N-1) of MORL-Baselines' ``CAPQL`` on each of ``--envs``
(default: ``mujoco_study.py``'s ids, ``mo-halfcheetah-v4`` and ``mo-hopper-2d-v4``, whose
MORL-Baselines anchors include CAPQL's) for ``--steps`` environment steps, timing the training
wall-clock; then evaluates every run exactly as ``mujoco_study.py`` evaluates GPB PPO (its
constants are imported from it): greedy episodes at 100 equally spaced weights, 5 each,
evaluation seed 0; the front is the mean discounted return (gamma 0.99) per weight; its
hypervolume above [-100, -100] and its EUM over 50 equally spaced weights. The greedy action
is CAPQL's ``eval(obs, w)`` (the tanh-squashed mean of its Gaussian policy), run through
``gpbppo.evaluation.mo.evaluate_agent`` as ``peer_envelope.py`` runs Envelope.

CAPQL runs with MORL-Baselines' default hyperparameters (those of ``CAPQL.__init__`` in
MORL-Baselines 1.3.0: learning rate 3e-4, tau 0.005, batch 128, two Q-networks, alpha 0.2,
net_arch [256, 256], replay buffer 1e6, learning_starts 1000, one gradient update per
environment step) with ``gamma`` the evaluation's 0.99, W&B logging off (``log=False``), on
``--device`` (cpu). Needs MORL-Baselines and MuJoCo (``pip install torch==2.13.0``, then
``pip install --no-deps morl-baselines==1.3.0 && pip install wandb``, and ``pip install
'gpbppo[mujoco]'``).

Prints one line per run (steps, training wall-clock, HV, EUM) and writes ``results.json``
(per run: the steps, training and evaluation seconds, the metrics, the front per weight and
CAPQL's config) and ``report.md`` (mean and std over seeds beside the anchors of
``mujoco_study.py``) into ``--out``, after each run; nothing else is written. A smoke run:
``--steps 300 --learning-starts 290 --weights 3 --episodes 1 --max-episode-steps 100``
(``--weights`` / ``--episodes`` other than 100 / 5 are not the protocol; the report says so;
``--max-episode-steps`` shortens the training episodes only, evaluation episodes keep the
environment's registered limit).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_average, machine  # noqa: E402
from mujoco_study import (  # noqa: E402
    ENVS,
    EPISODES,
    EUM_WEIGHTS,
    GAMMA,
    REFERENCE_POINT,
    WEIGHTS,
    results_table,
)

from gpbppo.evaluation.mo import equally_spaced_preferences, evaluate_agent  # noqa: E402

ALGORITHM = "CAPQL"


def capql_agent(
    env_id: str, seed: int, learning_starts: int | None, max_episode_steps: int | None, device
):
    """MORL-Baselines' CAPQL with its defaults (``learning_starts`` too unless given) and
    gamma ``GAMMA``, on a fresh MO-Gymnasium ``env_id``; every generator it draws from seeded."""
    import mo_gymnasium
    import torch
    from morl_baselines.multi_policy.capql.capql import CAPQL

    random.seed(seed)  # its replay buffer samples with the random module
    np.random.seed(seed)
    torch.manual_seed(seed)  # its networks' initialisation, weight sampler and policy noise
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = mo_gymnasium.make(env_id, **limit)
    env.reset(seed=seed)  # CAPQL.train resets unseeded: the env's generator goes on from here
    env.action_space.seed(seed)  # the random actions before learning_starts
    options = {} if learning_starts is None else {"learning_starts": learning_starts}
    return CAPQL(env, gamma=GAMMA, log=False, seed=seed, device=device, **options)


def run_one(env_id: str, seed: int, args) -> dict:
    """Train one CAPQL run for ``args.steps`` steps and evaluate it: its row of
    ``results.json``."""
    agent = capql_agent(env_id, seed, args.learning_starts, args.max_episode_steps, args.device)
    start = time.perf_counter()
    agent.train(total_timesteps=args.steps, eval_env=None, ref_point=np.asarray(REFERENCE_POINT))
    train_s = time.perf_counter() - start
    agent.env.close()
    k = agent.reward_dim
    preferences = equally_spaced_preferences(k, args.weights)
    front = evaluate_agent(agent, env_id, preferences, args.episodes, GAMMA, seed=0, progress=False)
    metrics = front.metrics(
        np.asarray(REFERENCE_POINT), eum_preferences=equally_spaced_preferences(k, EUM_WEIGHTS)
    )
    config = agent.get_config()
    return {
        "env_id": env_id,
        "algorithm": ALGORITHM,
        "seed": seed,
        "steps": args.steps,
        # CAPQL.train updates once per step from step learning_starts on
        "gradient_steps": max(0, args.steps - config["learning_starts"] + 1)
        * config["gradient_updates"],
        "train_s": train_s,
        "eval_s": front.wall_s,
        "weights": args.weights,
        "episodes": args.episodes,
        "metrics": metrics,
        "front": front.table(),
        "config": {
            **config,
            "device": str(agent.device),
            "max_episode_steps": args.max_episode_steps,
            "morl_baselines": version("morl-baselines"),
            "torch": version("torch"),
        },
    }


def report(results: list[dict], command: str, line: str) -> str:
    """``report.md`` from the rows of ``results.json``."""
    weights, episodes = results[0]["weights"], results[0]["episodes"]
    lines = [
        "# MORL-Baselines' CAPQL on MO-Gymnasium's MuJoCo environments",
        "",
        f"Command: `{command}`.",
        "",
        f"Machine: {line}.",
        "",
        f"Protocol (`mujoco_study.py`'s, MORL-Baselines'): greedy episodes at {weights} "
        f"equally spaced weights, {episodes} each; front = mean discounted return (gamma "
        f"{GAMMA}) per weight; hypervolume above {list(REFERENCE_POINT)}; EUM over "
        f"{EUM_WEIGHTS} equally spaced weights. This machine's runs: mean ± std over seeds, "
        "wall-clock of training per run. Anchors: MORL-Baselines' openrlbenchmark runs (2023, "
        "10 seeds, v4 environments, read from plots, about ±5%), wall-clock on their machine.",
        "",
    ]
    if (weights, episodes) != (WEIGHTS, EPISODES):
        lines += [
            f"**Not the protocol**: {weights} weights x {episodes} episodes instead of "
            f"{WEIGHTS} x {EPISODES} (a smoke run).",
            "",
        ]
    lines += results_table(results, f"{ALGORITHM} (this machine)")
    config = results[0]["config"]
    keys = ("learning_rate", "gamma", "tau", "batch_size", "num_q_nets", "alpha", "net_arch")
    keys += ("buffer_size", "learning_starts", "gradient_updates", "device")
    settings = ", ".join(f"{key} {config[key]}" for key in keys)
    lines += [
        "",
        f"Settings: MORL-Baselines {config['morl_baselines']}'s CAPQL defaults with gamma "
        f"{GAMMA} and the command's options: {settings}; torch {config['torch']}; W&B off.",
    ]
    if config["max_episode_steps"] is not None:
        lines += [
            "",
            f"Training episodes cut at {config['max_episode_steps']} steps "
            "(evaluation episodes: the environment's own limit).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/results/peer-capql")
    parser.add_argument("--envs", nargs="+", default=list(ENVS))
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps per run")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 per environment")
    parser.add_argument("--weights", type=int, default=WEIGHTS, help="evaluation weights")
    parser.add_argument("--episodes", type=int, default=EPISODES, help="episodes per weight")
    parser.add_argument(
        "--learning-starts", type=int, default=None, help="default: MORL-Baselines' (1000)"
    )
    parser.add_argument(
        "--max-episode-steps", type=int, default=None, help="training episodes' time limit"
    )
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    import torch

    line = (
        f"{machine()}; torch {torch.__version__} with {torch.get_num_threads()} threads; "
        f"load average {load_average()} (1, 5, 15 min) when it started"
    )
    print(line)
    given = sys.argv[1:] if argv is None else argv
    command = " ".join(["python benchmarks/peer_capql.py", *given])
    out = Path(args.out)
    results = []
    for env_id in args.envs:
        for seed in range(args.seeds):
            row = run_one(env_id, seed, args)
            results.append(row)
            metrics = row["metrics"]
            print(
                f"{env_id} seed {seed} {ALGORITHM} {row['steps']:,} steps: "
                f"train {row['train_s']:.0f} s, HV {metrics['eval/hypervolume']:,.1f}, "
                f"EUM {metrics['eval/eum']:.2f}"
            )
            out.mkdir(parents=True, exist_ok=True)  # after each run: a long run keeps them
            (out / "results.json").write_text(json.dumps(results, indent=1))
            (out / "report.md").write_text(report(results, command, line))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
