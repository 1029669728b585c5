"""How much longer than the optimal plan are a policy's routes at the corner preferences?

    python scripts/route_excess.py RUN_OR_CHECKPOINT [...] [--episodes 1000] [--greedy]

At a corner preference (one objective weighted 1) the return counts the items of that objective
collected within the horizon, so the optimal plan is the shortest walk through all of them
(``optimum_of_episodes``; 99.5% of gather-2obj's layouts fit in 25 steps). Where the optimal
plan and the policy both collect every valued item, the policy's *excess* is the step of its
last valued item minus the optimal plan's length: the steps its route wastes. Beside it the
nearest-first walk of the same layouts (ties broken at random): what a greedy "collect what is
near" route costs. Also the 0-weight items the policy collects before its last valued item (on
its route, where each is a detour unless it lies on a shortest path) and after it (in slack,
free). The episodes are ``gpbppo evaluate --seed 0``'s, the same for every model.

Why a script, not a command: it is a diagnostic of the routes of the gathering grids at the
corners only (between them the optimal plan need not collect every item, so "excess" has no
single meaning), used to choose the ablation's arms (docs/results/ablation/routing.md).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import (
    cell_distances,
    evaluation_episode_keys,
    evaluation_reset_keys,
    optimum_of_episodes,
    reset_states,
)
from gpbppo.policy import load_policy


def step_rewards(env, env_params, step):
    """``run_episodes``' record: each step's reward vector ``(K,)``."""
    return step.reward


def nearest_first_lengths(walls: np.ndarray, agent_pos, items, kind: int, seed: int = 0):
    """Length ``(E,)`` of the nearest-first walk through every item of ``kind`` (``items (E, H,
    W)``, 0 or objective + 1), by shortest-path distance; ties broken at random."""
    rng = np.random.default_rng(seed)
    dist = cell_distances(walls)
    width = walls.shape[1]
    lengths = np.zeros(len(items), np.int64)
    for e, (grid, (row, col)) in enumerate(
        zip(items.reshape(len(items), -1), agent_pos, strict=True)
    ):
        here, left = row * width + col, list(np.flatnonzero(grid == kind))
        while left:
            d = dist[here, left]
            here = left[rng.choice(np.flatnonzero(d == d.min()))]
            lengths[e] += d.min()
            left.remove(here)
    return lengths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="run directories or checkpoint files")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--greedy", action="store_true", help="most likely actions")
    args = parser.parse_args()
    header = (
        "| model | corner | % optimum | all valued (optimum) | optimal plan | policy | excess "
        "| nearest-first excess | 0-weight before / after |"
    )
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    nearest = {}
    for path in args.models:
        policy = load_policy(path)
        env, env_params = policy.env, policy.env_params
        actor = Actor(policy.network, policy.params, greedy=args.greedy)
        horizon = int(env_params.max_steps)
        num_objectives = env.num_objectives
        corners = np.eye(num_objectives, dtype=np.float32)
        keys = evaluation_episode_keys(jax.random.PRNGKey(0), len(corners), args.episodes)
        resets = evaluation_reset_keys(jax.random.PRNGKey(0), len(corners), args.episodes)
        for p, w in enumerate(corners):
            out = run_episodes(
                actor,
                env,
                env_params,
                Constant(jnp.broadcast_to(w, (args.episodes, num_objectives))),
                keys[p],
                horizon,
                record=step_rewards,
                preference_axis=0,
            )
            rewards = np.asarray(out.steps)  # (E, T, K)
            valued = rewards[..., p] > 0
            zero = (rewards.sum(-1) - rewards[..., p]) > 0
            t = np.arange(horizon)
            last = np.where(valued.any(1), np.where(valued, t, -1).max(1) + 1, 0)  # (E,)
            opt = optimum_of_episodes(env, env_params, resets[p], w)
            states = reset_states(env, env_params, resets[p])
            total = (np.asarray(states.items) == p + 1).sum((-2, -1))
            full = opt.objective_counts[:, p] == total
            both = full & (valued.sum(1) == total)
            layouts = (policy.config.env_id, p)  # the same layouts for every model of an env
            if layouts not in nearest:
                lengths = nearest_first_lengths(
                    np.asarray(env_params.walls),
                    np.asarray(states.agent_pos),
                    np.asarray(states.items),
                    p + 1,
                )
                nearest[layouts] = (lengths[full] - opt.num_steps[full]).mean()
            # the worthless items up to the last valued one: the runner counts them
            before = (np.asarray(out.rewards_to_last_gain).sum(-1) - valued.sum(1)).mean()
            after = zero.sum(1).mean() - before
            fraction = valued.sum(1).mean() / opt.returns.mean()
            print(
                f"| {path} | {w.astype(int).tolist()} | {100 * fraction:.1f} "
                f"| {both.sum() / full.sum():.2f} | {opt.num_steps[both].mean():.2f} "
                f"| {last[both].mean():.2f} | {(last[both] - opt.num_steps[both]).mean():.2f} "
                f"| {nearest[layouts]:.2f} | {before:.2f} / {after:.2f} |"
            )


if __name__ == "__main__":
    main()
