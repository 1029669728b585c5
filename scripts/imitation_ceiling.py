"""What can the network reach when it is told the optimal actions? (the imitation ceiling)

    python scripts/imitation_ceiling.py [--env gather-2obj] [--preset aligned]
        [--set FIELD=VALUE ...] [--init RUN] [--rounds 4] [--episodes 1000] [--epochs 5]
        [--loss regret|cross_entropy] [--preference 0.7,0.3 ...] [--eval-episodes 1000]
        [--seed 0] [--out X.json] [--save NET.npz]

Trains the network of a preset (or of the run ``--init`` names, from its parameters) by
DAgger on the exact optimum's actions (``gpbppo.experiments.imitation``): each round plays
``--episodes`` episodes at preferences from the preset's training distribution, labels every
state with what each action gives away against the exact optimum and trains ``--epochs``
passes of ``--loss`` over all states labelled so far (the policy's expected regret, or the
cross-entropy of its mass on the optimal actions). After each round (and, with ``--init``,
before the first: round 0) it prints the share of states whose most likely action is optimal
(of all labelled so far, and of the round's new states before it trains on them) and the
paired % of the optimum at each preference, sampled and greedy, on the episodes
``gpbppo evaluate --seed 0`` plays (those every ablation arm is scored on).

Why a script, not a command: a diagnostic of the gathering grids used to choose the ablation's
arms (docs/results/ablation), as ``scripts/step_regret.py`` is.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from gpbppo.checkpoint import save_checkpoint
from gpbppo.cli.fields import parse_overrides
from gpbppo.experiments.imitation import LOSSES, REGRET, dagger
from gpbppo.policy import load_policy
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import format_preference, parse_preference
from gpbppo.results_io import write_json

DEFAULT_PREFERENCES = ([1.0, 0.0], [0.9, 0.1], [0.7, 0.3], [0.5, 0.5], [0.0, 1.0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument("--preset", default="aligned")
    parser.add_argument("--set", action="append", metavar="FIELD=VALUE", dest="overrides")
    parser.add_argument("--init", help="a run or checkpoint: its config and parameters")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=1000, help="played per round")
    parser.add_argument("--epochs", type=int, default=5, help="passes over the set per round")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument(
        "--loss",
        choices=LOSSES,
        default=REGRET,
        help="regret: the expected regret of the policy's action (a mistake costs what it "
        "gives away); cross_entropy: -log of the probability on the optimal actions",
    )
    parser.add_argument("--preference", action="append", type=parse_preference)
    parser.add_argument("--eval-episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="write the rounds' rows as JSON here")
    parser.add_argument(
        "--save",
        help="write the trained network as a checkpoint file (.npz) that gpbppo evaluate, "
        "load_policy and --init read",
    )
    args = parser.parse_args()
    params = None
    if args.init:
        policy = load_policy(args.init)
        config, params = policy.config, policy.params
    else:
        overrides = parse_overrides(args.overrides)
        config = PPOConfig.from_preset(args.preset, env_id=args.env, **overrides).validate()
    preferences = np.asarray(args.preference or DEFAULT_PREFERENCES, np.float32)
    start = time.perf_counter()
    trained, rows = dagger(
        config,
        rounds=args.rounds,
        episodes=args.episodes,
        epochs=args.epochs,
        preferences=preferences,
        eval_episodes=args.eval_episodes,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        seed=args.seed,
        params=params,
        loss=args.loss,
    )
    seconds = time.perf_counter() - start
    recorded = {**vars(args), "preference": preferences.tolist()}  # JSON: lists, not arrays
    labels = [format_preference(w) for w in preferences]
    header = (
        "| round | states | loss | optimal argmax | on new states | " + " | ".join(labels) + " |"
    )
    print(f"loss: {args.loss}")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for row in rows:
        cells = [
            f"{100 * s['fraction_of_optimum']:.1f} ({100 * g['fraction_of_optimum']:.1f})"
            for s, g in zip(row["sampled"], row["greedy"], strict=True)
        ]
        fit = (
            "- | - | -"
            if row["loss"] is None
            else f"{row['loss']:.4f} | {100 * row['accuracy']:.1f}% | "
            f"{100 * row['unseen_accuracy']:.1f}%"
        )
        print(f"| {row['round']} | {row['states']} | {fit} | " + " | ".join(cells) + " |")
    print(f"% of the optimum sampled (greedy); {seconds:.0f} s")
    if args.save:
        meta = {"config": config.to_dict(), "env_id": config.env_id, "imitation": recorded}
        save_checkpoint(Path(args.save), {"params": trained}, meta)
        print(f"network: {args.save}")
    if args.out:
        write_json(Path(args.out), {"args": recorded, "seconds": seconds, "rounds": rows})
        print(f"rows: {args.out}")


if __name__ == "__main__":
    main()
