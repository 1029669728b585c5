"""Evaluation throughput (episodes/s) of the preference sweeps against the PyTorch peer.

Usage: python benchmarks/eval_throughput.py [--episodes-2obj 20] [--episodes-3obj 2] [--no-torch]

Sweeps: the 101-preference 0.01 grid of ``gather-2obj`` and the 5151-preference grid of
``gather-3obj`` (docs/spec.md §4), actions sampled, ``max_steps`` steps per episode, one freshly
initialised network shared by both implementations (its weights copied into the PyTorch
module). The PyTorch reference is timed two ways, in the same invocation:
  - per preference (CleanRL style: one vectorised env of ``episodes`` envs per preference),
  - all episodes of the sweep as one batch (the strongest NumPy/PyTorch formulation).
Also printed: the network's FLOPs per episode (XLA cost analysis of one forward pass, times
the horizon) and the episodes/s the measured fp32 matmul peak allows at that cost, a ceiling
no implementation of this network on this machine can pass.
"""

from __future__ import annotations

import argparse
import time

import jax
from common import _flops, import_peers, machine, matmul_peak, torch_available

from gpbppo.evaluation.rollout import evaluate
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.preferences import evaluation_grid


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes-2obj", type=int, default=20, help="episodes per preference")
    parser.add_argument("--episodes-3obj", type=int, default=2, help="episodes per preference")
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    args = parser.parse_args()
    print(machine())
    use_torch = not args.no_torch and torch_available()
    if use_torch:
        import_peers()
        import torch_ppo

    peak = matmul_peak()
    print(f"fp32 matmul peak (jnp.dot, square 1024-3072): {peak:,.0f} GFLOP/s")
    for env_id, episodes in (
        ("gather-2obj", args.episodes_2obj),
        ("gather-3obj", args.episodes_3obj),
    ):
        config = PPOConfig(env_id=env_id)
        ppo = PPO.create(config)
        params = ppo.init(jax.random.PRNGKey(0)).params
        policy = policy_from_params(config, params)
        prefs = evaluation_grid(ppo.env.num_objectives)
        total = len(prefs) * episodes
        evaluate(policy, prefs, episodes, jax.random.PRNGKey(0))  # compile
        seconds = timed(lambda: evaluate(policy, prefs, episodes, jax.random.PRNGKey(1)))  # noqa: B023
        jax_eps = total / seconds
        obs = jax.numpy.zeros((1, *ppo.env.observation_shape))
        forward = _flops(ppo.network.apply, params, obs, jax.numpy.asarray(prefs[:1]))
        per_episode = forward * int(policy.env_params.max_steps)
        ceiling = peak * 1e9 / per_episode
        line = (
            f"{env_id}, {len(prefs)} preferences x {episodes} episodes: JAX {jax_eps:,.0f} "
            f"episodes/s ({per_episode / 1e6:.0f} MFLOP/episode; the matmul peak allows at most "
            f"{ceiling:,.0f} episodes/s)"
        )
        if use_torch:
            import torch

            agent = torch_ppo.load_flax_params(
                torch_ppo.Agent(ppo.env.observation_shape, ppo.env.num_objectives), params
            )
            with torch.inference_mode():
                per_pref = timed(
                    lambda: [torch_ppo.evaluate(agent, env_id, w[None], episodes) for w in prefs]  # noqa: B023
                )
                batched = timed(lambda: torch_ppo.evaluate(agent, env_id, prefs, episodes))  # noqa: B023
            line += (
                f"; PyTorch per preference {total / per_pref:,.0f} episodes/s "
                f"(ratio {jax_eps * per_pref / total:.1f}x), "
                f"PyTorch one batch {total / batched:,.0f} episodes/s "
                f"(ratio {jax_eps * batched / total:.1f}x); peak-FLOP ceiling / PyTorch "
                f"per preference {ceiling * per_pref / total:.1f}x"
            )
        print(line, flush=True)


if __name__ == "__main__":
    main()
