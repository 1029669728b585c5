"""Evaluation throughput (episodes/s) of the preference sweeps against the PyTorch peer.

Usage: python benchmarks/eval_throughput.py [--env gather-2obj gather-3obj]
           [--episodes-2obj 20] [--episodes-3obj 2] [--precisions float32 bf16]
           [--batch-sizes 1024 2048 ...] [--repeats 3] [--no-per-preference] [--no-torch]

Sweeps: the 101-preference 0.01 grid of ``gather-2obj`` and the 5151-preference grid of
``gather-3obj`` (docs/spec.md §4), actions sampled, ``max_steps`` steps per episode, one freshly
initialised network shared by every implementation (its weights copied into the PyTorch
module). Timed in the same invocation, each the best of ``--repeats`` after a warm-up call:

- ours (``gpbppo.evaluation.rollout.evaluate``) at each ``--precisions``: the policy's network
  in float32, and with ``precision="bf16"`` (bf16 operands, fp32 accumulation: the network a
  bf16 run trains and is evaluated with); at the default batch size, and at each
  ``--batch-sizes`` (the measurement that chooses ``rollout.DEFAULT_BATCH_SIZE``; every batch
  size plays the same episodes, checked);
- the PyTorch reference per preference (CleanRL style: one vectorised env of ``episodes``
  envs per preference; fp32; ``--no-per-preference`` skips it, it takes minutes on
  ``gather-3obj``), all episodes of the sweep as one batch in fp32 (the strongest
  NumPy/PyTorch formulation), and that batch under ``torch.autocast("cpu", bfloat16)`` (the
  peer at its best).

Printed: episodes/s of each, ours over each peer figure, whether the issue's target (issue 17:
at least 2x the batched fp32 PyTorch evaluation on both grids) is met, and the FLOP ceiling:
the network's FLOPs per episode (XLA cost analysis of one forward pass, times the horizon) at
the measured fp32 and bf16-operand matmul peaks, episodes/s no implementation of this network
can pass on this machine at that precision.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import (
    _flops,
    best_time,
    import_peers,
    load_average,
    machine,
    matmul_peak,
    torch_available,
)

from gpbppo.evaluation.rollout import DEFAULT_BATCH_SIZE, evaluate
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPO, PPOConfig
from gpbppo.preferences import evaluation_grid

TARGET = 2.0  # issue 17: the sweeps at >= 2x the batched fp32 PyTorch evaluation
EPISODES = {"gather-2obj": 20, "gather-3obj": 2}


def bf16_matmul_peak(sizes: tuple[int, ...] = (1024, 2048, 3072), repeats: int = 5) -> float:
    """GFLOP/s of square matmuls with bf16 operands and fp32 accumulation (the bf16 network's
    contraction), the best over ``sizes``: ``common.matmul_peak``'s measurement in bf16."""
    best = 0.0
    for n in sizes:
        a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32).astype(jnp.bfloat16)
        b = jax.random.normal(jax.random.PRNGKey(1), (n, n), jnp.float32).astype(jnp.bfloat16)
        dot = jax.jit(lambda a, b: jnp.dot(a, b, preferred_element_type=jnp.float32))
        dot(a, b).block_until_ready()
        seconds = best_time(lambda: dot(a, b).block_until_ready(), repeats)  # noqa: B023
        best = max(best, 2 * n**3 / seconds / 1e9)
    return best


def ours(policy, prefs, episodes: int, batch_size: int, repeats: int):
    """(episodes/s, objective rewards ``(P, E, K)``) of our sweep, compiled by a warm-up call
    on another key (the same program: same shapes)."""
    evaluate(policy, prefs, episodes, jax.random.PRNGKey(0), batch_size=batch_size)
    results = []

    def run():
        results.append(
            evaluate(policy, prefs, episodes, jax.random.PRNGKey(1), batch_size=batch_size)
        )

    seconds = best_time(run, repeats)
    return len(prefs) * episodes / seconds, results[-1].objective_rewards


def ratio_line(name: str, eps: float, peers: dict[str, float]) -> str:
    cells = ", ".join(f"{eps / rate:.2f}x {peer}" for peer, rate in peers.items())
    return f"  ours {name} over PyTorch: {cells}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=list(EPISODES), choices=list(EPISODES))
    parser.add_argument("--episodes-2obj", type=int, default=20, help="episodes per preference")
    parser.add_argument("--episodes-3obj", type=int, default=2, help="episodes per preference")
    parser.add_argument("--precisions", nargs="+", default=["float32", "bf16"])
    parser.add_argument(
        "--batch-sizes", nargs="*", type=int, default=[], help="also time ours at these"
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed calls; the best counts")
    parser.add_argument(
        "--no-per-preference", action="store_true", help="skip the per-preference peer"
    )
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    args = parser.parse_args()
    print(machine())
    print(f"load average before: {load_average()}")
    use_torch = not args.no_torch and torch_available()
    if use_torch:
        import_peers()
        import torch
        import torch_ppo

        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    elif not args.no_torch:
        print("torch not installed (pip install torch==2.13.0): our figures only")

    peaks = {"float32": matmul_peak(), "bf16": bf16_matmul_peak()}
    print(
        f"matmul peak (square 1024-3072): fp32 {peaks['float32']:,.0f} GFLOP/s, bf16 operands "
        f"with fp32 accumulation {peaks['bf16']:,.0f} GFLOP/s"
    )
    met = {}
    for env_id in args.env:
        episodes = args.episodes_2obj if env_id == "gather-2obj" else args.episodes_3obj
        base = PPOConfig(env_id=env_id)
        ppo = PPO.create(base)
        params = ppo.init(jax.random.PRNGKey(0)).params  # the same tree at every precision
        prefs = evaluation_grid(ppo.env.num_objectives)
        total = len(prefs) * episodes
        horizon = int(ppo.env_params.max_steps)
        print(f"{env_id}: {len(prefs)} preferences x {episodes} episodes = {total:,} episodes")

        # the network's arithmetic, from the float32 program (a bf16 program's count adds its
        # casts): one forward pass of one observation, times the horizon
        obs = jnp.zeros((1, *ppo.env.observation_shape))
        fp32 = policy_from_params(base.replace(precision="float32"), params).network
        per_episode = _flops(fp32.apply, params, obs, jnp.asarray(prefs[:1])) * horizon
        rates = {}
        for precision in args.precisions:
            config = base.replace(precision=precision)
            policy = policy_from_params(config, params)
            rates[precision], played = ours(
                policy, prefs, episodes, DEFAULT_BATCH_SIZE, args.repeats
            )
            ceiling = peaks.get(precision, peaks["float32"]) * 1e9 / per_episode
            print(
                f"  ours {precision} (batch {DEFAULT_BATCH_SIZE}): {rates[precision]:,.0f} "
                f"episodes/s ({per_episode / 1e6:.0f} MFLOP/episode; the {precision} matmul "
                f"peak allows at most {ceiling:,.0f} episodes/s)",
                flush=True,
            )
            for batch_size in args.batch_sizes:
                rate, other = ours(policy, prefs, episodes, batch_size, args.repeats)
                same = "same episodes" if np.array_equal(other, played) else "EPISODES DIFFER"
                print(f"    batch {batch_size}: {rate:,.0f} episodes/s ({same})", flush=True)

        if not use_torch:
            continue
        agent = torch_ppo.load_flax_params(
            torch_ppo.Agent(ppo.env.observation_shape, ppo.env.num_objectives), params
        )
        peers = {}
        with torch.inference_mode():
            if not args.no_per_preference:
                seconds = best_time(
                    lambda: [torch_ppo.evaluate(agent, env_id, w[None], episodes) for w in prefs],  # noqa: B023
                    1,
                )
                peers["per preference"] = total / seconds
            torch_ppo.evaluate(agent, env_id, prefs[:2], episodes)  # warm-up
            seconds = best_time(
                lambda: torch_ppo.evaluate(agent, env_id, prefs, episodes),  # noqa: B023
                args.repeats,
            )
            peers["batched fp32"] = total / seconds

            def autocast_batch():
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    torch_ppo.evaluate(agent, env_id, prefs, episodes)  # noqa: B023

            autocast_batch()
            peers["batched bf16 autocast"] = total / best_time(autocast_batch, args.repeats)
        print(
            "  PyTorch: "
            + ", ".join(f"{name} {rate:,.0f} episodes/s" for name, rate in peers.items())
        )
        for precision, rate in rates.items():
            print(ratio_line(precision, rate, peers))
        best = max(rates, key=rates.get)
        ratio = rates[best] / peers["batched fp32"]
        met[env_id] = ratio >= TARGET
        sweep = (
            ""
            if episodes == EPISODES[env_id]
            else f" (not the issue's sweep of {EPISODES[env_id]} episodes per preference)"
        )
        print(
            f"  target (issue 17): >= {TARGET:.0f}x the batched fp32 PyTorch evaluation; ours at "
            f"its best ({best}) {ratio:.2f}x: {'met' if met[env_id] else 'NOT met'}{sweep}",
            flush=True,
        )
    if met:
        print(f"target met on {sum(met.values())} of {len(met)} grids")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
