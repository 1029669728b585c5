"""The thesis study (``gpbppo reproduce``) as coarse tasks: one per model to train, and the
0.01-grid evaluation split into blocks of preferences.

Each task function is module-level and takes plain values (config dicts, paths), so a Ray
worker runs exactly what the local backend runs; each writes files that mark it done.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from gpbppo.checkpoint import checkpoint_name
from gpbppo.evaluation.rollout import EpisodeResults, evaluate
from gpbppo.files import atomic_write_bytes
from gpbppo.ppo.config import PPOConfig
from gpbppo.scale.runner import Task, run_tasks


def final_checkpoint(run_dir: Path, config: PPOConfig) -> Path:
    """The checkpoint a finished run of ``config`` leaves in ``run_dir``."""
    return Path(run_dir) / "checkpoints" / checkpoint_name(config.num_updates * config.batch_size)


def plain(config: PPOConfig) -> dict:
    """``config`` as plain JSON values for a task's arguments: ``to_dict``, so a variant's
    ``env_id`` travels as its whole definition to workers of other processes."""
    return json.loads(json.dumps(config.to_dict()))


def train_task(config: dict, seed: int, out: str, progress: bool = False) -> str:
    """Train one run (resuming it if it has checkpoints); returns the final checkpoint."""
    from gpbppo.training import train

    cfg = PPOConfig.from_dict(config)
    resume = Path(out).exists() and any(Path(out).glob("checkpoints/step_*.npz"))
    train(None if resume else cfg, seed=seed, out=out, progress=progress, resume=resume)
    return str(final_checkpoint(Path(out), cfg))


def train_many_task(
    config: dict, preferences: list, seed: int, outs: list[str], progress: bool = False
) -> list[str]:
    """Standard PPO at several preferences as one vmapped program (``train_many``)."""
    from gpbppo.training import train_many

    cfg = PPOConfig.from_dict(config)
    train_many(cfg, [tuple(p) for p in preferences], seed, outs, progress=progress)
    return [str(final_checkpoint(Path(o), cfg)) for o in outs]


def evaluate_block_task(
    checkpoint: str, preferences: list, first: int, episodes: int, seed: int, out: str
) -> str:
    """Evaluate preferences ``first .. first + len(preferences) - 1`` of a sweep; the
    episodes are the whole sweep's (``evaluate(..., first_index=first)``)."""
    from gpbppo.policy import load_policy

    policy = load_policy(checkpoint)
    results = evaluate(
        policy, np.asarray(preferences), episodes, jax.random.PRNGKey(seed), first_index=first
    )
    # atomic (then the folder fsynced): the block is done only once its file is whole
    atomic_write_bytes(
        Path(out),
        lambda handle: np.savez(
            handle,
            returns=results.returns,
            objective_rewards=results.objective_rewards,
            rewards_to_last_gain=results.rewards_to_last_gain,
        ),
    )
    return out


def evaluate_in_blocks(
    checkpoint: str | Path,
    preferences: np.ndarray,
    episodes: int,
    seed: int,
    blocks: int,
    work_dir: Path,
    backend,
    progress: bool = False,
) -> EpisodeResults:
    """``evaluate`` of ``preferences (P, K)`` split into ``blocks`` tasks on ``backend``;
    equal to one ``evaluate`` call with the same key, whatever the split."""
    prefs = np.asarray(preferences, np.float32)
    edges = np.linspace(0, len(prefs), blocks + 1).round().astype(int)
    tasks = []
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        if hi <= lo:
            continue
        out = Path(work_dir) / f"block-{b:03d}-of-{blocks:03d}.npz"
        tasks.append(
            Task(
                f"evaluate {Path(checkpoint).name} preferences {lo}-{hi - 1}",
                evaluate_block_task,
                {
                    "checkpoint": str(checkpoint),
                    "preferences": prefs[lo:hi].tolist(),
                    "first": int(lo),
                    "episodes": episodes,
                    "seed": seed,
                    "out": str(out),
                },
                (out,),
            )
        )
    report = run_tasks(tasks, backend, progress)
    report.raise_if_failed()
    parts = [np.load(t.outputs[0]) for t in tasks]
    # blocks written before the items up to the last gain were recorded lack them
    recorded = all("rewards_to_last_gain" in p for p in parts)
    return EpisodeResults(
        preferences=prefs,
        returns=np.concatenate([p["returns"] for p in parts]),
        objective_rewards=np.concatenate([p["objective_rewards"] for p in parts]),
        rewards_to_last_gain=np.concatenate([p["rewards_to_last_gain"] for p in parts])
        if recorded
        else None,
    )
