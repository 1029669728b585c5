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
  same observation without that item (so only the mask differs), would go another way;
- *turned away*: of the steps that move into an empty cell, the share at which it would go
  another way were a 0-weight item there.

A policy whose choice of direction cannot see such an item (``direction_logits``) has 0 for
both.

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


def turned_away(network, params, env, obs, actions, steps, preference, hidden_objective) -> float:
    """The share of ``steps`` (indices into ``obs (N, H, W, C)``, ``actions (N,)``) at which the
    greedy policy at ``preference (K,)``, shown the same observation with the cell it entered
    toggled (its item taken out; or, where it was empty, an item of ``hidden_objective`` put
    in), goes another way. Where ``preference`` gives the toggled item no weight, and the item
    planes are scaled by it, the toggle changes only the no-op mask. NaN for no steps."""
    if not len(steps):
        return float("nan")
    groups = direction_groups(env.action_directions)
    directions = np.asarray(env.action_directions)
    agent = np.argwhere(obs[steps, :, :, env.agent_channel] > 0)[:, 1:]
    row, col = (agent + directions[actions[steps]]).T
    first, stop = env.item_channels
    toggled = obs[steps].copy()
    cells = toggled[np.arange(len(steps)), row, col]  # (n, C)
    empty = cells[:, first:stop].sum(-1) == 0
    cells[:, first:stop] = 0.0
    cells[empty, first + hidden_objective] = 1.0
    toggled[np.arange(len(steps)), row, col] = cells
    w = jnp.broadcast_to(jnp.asarray(preference, jnp.float32), (len(steps), len(preference)))
    logits, _ = network.apply(params, jnp.asarray(toggled), w)
    chosen = np.asarray(jnp.argmax(logits, -1))
    return float((groups[chosen] != groups[actions[steps]]).mean())


def _share(share: float, count: int) -> str:
    """A share of ``count`` steps ± its binomial standard error."""
    return f"{share:.2f} ± {np.sqrt(share * (1 - share) / max(count, 1)):.2f} (of {count})"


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
        "(optimal plans) | 0-weight collected | drawn by the mask | turned away by the mask |"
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
            obs, actions, rewards = (
                obs.reshape(-1, *obs.shape[2:]),
                actions.reshape(-1),
                rewards.reshape(-1, rewards.shape[-1]),
            )
            hidden = int(np.flatnonzero(w == 0)[0])  # an objective the corner gives no weight
            worthless = np.flatnonzero((rewards @ w == 0) & (rewards.sum(-1) > 0))
            drawn = turned_away(
                policy.network, policy.params, env, obs, actions, worthless, w, hidden
            )
            moves = np.flatnonzero(actions < 4)  # a move the mask leaves enters an empty cell
            avoided = turned_away(
                policy.network, policy.params, env, obs, actions, moves, w, hidden
            )
            print(
                f"| {path} | {w.astype(int).tolist()} | {on_way.mean():.2f} ({plan_way.mean():.2f}) "
                f"| {last.mean():.2f} ({plans.num_steps.mean():.2f}) "
                f"| {len(worthless) / args.episodes:.2f} | {_share(drawn, len(worthless))} "
                f"| {_share(avoided, len(moves))} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
