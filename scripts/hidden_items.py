"""Does the no-op mask show a policy the items its input hides?

    python scripts/hidden_items.py RUN_OR_CHECKPOINT [...] [--episodes 200] [--corner K ...]

With ``preference_input`` "scaled" an objective of weight 0 is not in the network's input, yet
``mask_no_ops`` reads every item from the observation: in a direction holding an item the
move is masked and the collect is not, elsewhere the other way round. A policy with a logit per
action can then tell a hidden item next to it from an empty cell, and one whose collect logits
run above its move logits walks into it. At each corner preference, on ``gpbppo evaluate
--seed 0``'s episodes played greedily, this prints:

- the 0-weight items collected before the last valued one (on the way) and the optimal plans'
  count for the same layouts (``optimum_of_episodes``: of the shortest paths, the fewest);
- the steps to the last valued item, the policy's and the optimal plan's;
- *drawn*: of the steps that collect a 0-weight item, the share at which the policy, shown the
  same observation without that item (so only the mask differs), would go another way. A policy
  whose choice of direction cannot see the item (``direction_logits``) has 0.

Why a script, not a command: a diagnostic of one option of the gathering grids' network, used
to choose the preset (docs/results/ablation/hidden-items.md), as ``scripts/route_excess.py`` is.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import (
    evaluation_episode_keys,
    evaluation_reset_keys,
    optimum_of_episodes,
)
from gpbppo.networks import direction_groups
from gpbppo.policy import load_policy


def steps_seen(env, env_params, step):
    """``run_episodes``' record: the observation, the action and the reward of each step."""
    return step.observation, step.action, step.reward


def drawn_by_mask(network, params, env, obs, actions, rewards, preference) -> tuple[int, float]:
    """Of the steps that collect an item worth nothing at ``preference (K,)`` (``obs (N, H, W,
    C)``, ``actions (N,)``, ``rewards (N, K)``), how many there are and the share at which the
    greedy policy, given the same observation with that item taken out, goes another way."""
    worthless = (rewards @ np.asarray(preference) == 0) & (rewards.sum(-1) > 0)
    hits = np.flatnonzero(worthless)
    if not len(hits):
        return 0, float("nan")
    groups = direction_groups(env.action_directions)
    directions = np.asarray(env.action_directions)
    agent = np.argwhere(obs[hits, :, :, env.agent_channel] > 0)[:, 1:]
    target = agent + directions[actions[hits]]
    first, stop = env.item_channels
    without = obs[hits].copy()
    without[np.arange(len(hits)), target[:, 0], target[:, 1], first:stop] = 0.0
    w = jnp.broadcast_to(jnp.asarray(preference, jnp.float32), (len(hits), len(preference)))
    logits, _ = network.apply(params, jnp.asarray(without), w)
    chosen = np.asarray(jnp.argmax(logits, -1))
    return len(hits), float((groups[chosen] != groups[actions[hits]]).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="run directories or checkpoint files")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument(
        "--corner", type=int, nargs="+", help="the objectives whose corners to play (default: all)"
    )
    args = parser.parse_args()
    header = (
        "| model | corner | 0-weight on the way (optimal plans) | steps to the last valued "
        "(optimal plans) | 0-weight collected | drawn by the mask |"
    )
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for path in args.models:
        policy = load_policy(path)
        env, env_params = policy.env, policy.env_params
        horizon = int(env_params.max_steps)
        corners = np.eye(env.num_objectives, dtype=np.float32)
        keys = evaluation_episode_keys(jax.random.PRNGKey(0), len(corners), args.episodes)
        resets = evaluation_reset_keys(jax.random.PRNGKey(0), len(corners), args.episodes)
        actor = Actor(policy.network, policy.params, greedy=True)
        for p, w in enumerate(corners):
            if args.corner is not None and p not in args.corner:
                continue
            out = run_episodes(
                actor, env, env_params, Constant(jnp.asarray(w)), keys[p], horizon, steps_seen
            )
            obs, actions, rewards = (np.asarray(x) for x in out.steps)  # (E, T, ...)
            valued = rewards[..., p] > 0
            last = np.where(valued.any(1), np.where(valued, np.arange(horizon), -1).max(1) + 1, 0)
            on_way = np.asarray(out.rewards_to_last_gain).sum(-1) - valued.sum(1)
            plans = optimum_of_episodes(env, env_params, resets[p], w)
            plan_way = plans.objective_counts.sum(-1) - plans.objective_counts[:, p]
            count, drawn = drawn_by_mask(
                policy.network,
                policy.params,
                env,
                obs.reshape(-1, *obs.shape[2:]),
                actions.reshape(-1),
                rewards.reshape(-1, rewards.shape[-1]),
                w,
            )
            print(
                f"| {path} | {w.astype(int).tolist()} | {on_way.mean():.2f} ({plan_way.mean():.2f}) "
                f"| {last.mean():.2f} ({plans.num_steps.mean():.2f}) | {count / args.episodes:.2f} "
                f"| {drawn:.2f} ± {np.sqrt(drawn * (1 - drawn) / max(count, 1)):.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
