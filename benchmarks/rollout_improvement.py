"""What rollout improvement costs: episodes/s of a policy's greedy play and of its rollout
improvement (docs/spec.md §5.5), on the same layouts, in one invocation.

Usage: python benchmarks/rollout_improvement.py [RUN_OR_CHECKPOINT] [--env gather-2obj]
           [--episodes 64] [--preference 0.7,0.3] [--repeats 2]

With a run or checkpoint, its policy; without, a freshly initialised network of the preset
``aligned`` on ``--env`` (the cost depends on the network and the grid, not on the weights).
Each figure is the best of ``--repeats`` after a warm-up call (the compile); printed with the
ratio, beside the network passes the improvement makes per step by construction (every action,
then the greedy policy for the steps left: ``A (T - 1 - t)`` before step ``t``).
"""

from __future__ import annotations

import argparse

import jax
import numpy as np
from common import best_time, load_average, machine

from gpbppo.evaluation.rollout import evaluate
from gpbppo.networks import init_params
from gpbppo.policy import load_policy, policy_from_params
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.preferences import parse_preference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default=None)
    parser.add_argument("--env", default="gather-2obj")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--preference", default="0.7,0.3")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()

    if args.run is not None:
        policy = load_policy(args.run)
    else:
        config = PPOConfig.from_preset("aligned", env_id=args.env).validate()
        ppo = PPO.create(config)
        params = init_params(ppo.network, jax.random.PRNGKey(0), ppo.env.observation_shape)
        policy = policy_from_params(config, params, env=ppo.env, env_params=ppo.env_params)
    preference = [parse_preference(args.preference, policy.num_objectives)]
    key = jax.random.PRNGKey(0)
    horizon = int(policy.env_params.max_steps)
    actions = policy.env.num_actions
    print(machine())
    print(f"load before: {load_average()}")

    def run(improve: bool):
        results = evaluate(
            policy, preference, args.episodes, key, greedy=True, rollout_improvement=improve
        )
        return results.returns

    rates, returns = {}, {}
    for name, improve in (("greedy", False), ("rollout improvement", True)):
        returns[name] = run(improve)  # warm-up: the compile
        rates[name] = args.episodes / best_time(lambda improve=improve: run(improve), args.repeats)
    gained = returns["rollout improvement"] - returns["greedy"]
    passes = actions * (horizon - 1) / 2  # per step on average, plus the greedy step's own
    print(
        f"{policy.env_id}, {args.episodes} episodes at {args.preference}, {horizon} steps, "
        f"{actions} actions: greedy {rates['greedy']:,.1f} episodes/s, rollout improvement "
        f"{rates['rollout improvement']:,.2f} episodes/s, **{rates['greedy'] / rates['rollout improvement']:.0f}x** "
        f"the time (network passes per step: 1 against about {passes + 1:.0f}); return "
        f"{returns['greedy'].mean():.3f} -> {returns['rollout improvement'].mean():.3f}, "
        f"{int((gained < -1e-5).sum())} episodes below greedy"
    )
    print(f"load after: {load_average()}")
    np.testing.assert_array_less(-1e-5, gained)  # the guarantee, on these layouts


if __name__ == "__main__":
    main()
