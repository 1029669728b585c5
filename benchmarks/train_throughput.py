"""Training throughput of GPB PPO (env steps/s, Table A.1 settings) in float32 and in bf16
(``precision="bf16"``: bf16 operands, fp32 accumulation) against the PyTorch peer in fp32 and
under bf16 autocast, and the achieved FLOP rate against this machine's measured matmul peaks.

Usage: python benchmarks/train_throughput.py [--env gather-2obj gather-3obj] [--updates 40]
           [--precisions float32 bf16] [--no-torch] [--no-autocast]

In one invocation: the fp32 and the bf16-operand / fp32-accumulate matmul peaks; then for
each environment and precision, JAX steps/s (best of 3 timed calls of ``--updates`` updates,
compile excluded) with XLA's FLOPs per training step and the GFLOP/s they imply as a fraction
of that precision's peak; the PyTorch reference's steps/s measured the same way in fp32 and
with ``torch.autocast("cpu", dtype=torch.bfloat16)`` (when ``torch`` is installed: ``pip
install torch==2.13.0``); and every JAX figure's ratio to both peers, against the issue-17
targets (>= 2x the fp32 peer, >= 1.3x the autocast peer).
"""

from __future__ import annotations

import argparse

from common import machine, print_peaks, torch_peer, training_throughput

from gpbppo.ppo import PPOConfig
from gpbppo.ppo.config import PRECISIONS

# issue 17's targets: training steps/s over the PyTorch peer, fp32 and bf16 autocast
TARGETS = {"PyTorch fp32": 2.0, "PyTorch bf16 autocast": 1.3}


def jax_throughput(
    env_id: str, updates: int, precision: str = "float32", repeats: int = 3
) -> tuple[float, float, float]:
    """``(steps/s, seconds of the first call incl. compile, FLOPs per step)``."""
    return training_throughput(PPOConfig(env_id=env_id, precision=precision), updates, repeats)


def ratio_line(label: str, sps: float, peers: dict[str, float]) -> str:
    """``label``'s ratio to each peer, with the target and whether it is met."""
    parts = []
    for peer, peer_sps in peers.items():
        ratio, target = sps / peer_sps, TARGETS[peer]
        verdict = "met" if ratio >= target else "NOT met"
        parts.append(f"{ratio:.2f}x {peer} (target >= {target}x: {verdict})")
    return f"  {label}: " + "; ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS))
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    parser.add_argument("--no-autocast", action="store_true", help="skip its autocast mode")
    args = parser.parse_args()
    print(machine())
    peaks = print_peaks()
    torch_ppo = torch_peer(args.no_torch)
    for env_id in args.env:
        rates = {}
        for precision in args.precisions:
            sps, compile_s, flops = jax_throughput(env_id, args.updates, precision)
            rates[precision] = sps
            gflops = sps * flops / 1e9
            print(
                f"{env_id} JAX {precision}: {sps:,.0f} steps/s (first call {compile_s:.1f}s); "
                f"{flops / 1e6:.1f} MFLOP/step -> {gflops:.0f} GFLOP/s = "
                f"{gflops / peaks[precision]:.0%} of the {precision} peak",
                flush=True,
            )
        if "float32" in rates and "bf16" in rates:
            print(f"  bf16 / float32: {rates['bf16'] / rates['float32']:.2f}x")
        if torch_ppo is None:
            continue
        peers = {"PyTorch fp32": torch_ppo.train_throughput(env_id, updates=args.updates)}
        if not args.no_autocast:
            peers["PyTorch bf16 autocast"] = torch_ppo.train_throughput(
                env_id, updates=args.updates, autocast=True
            )
        print(
            f"{env_id} " + "; ".join(f"{peer} {sps:,.0f} steps/s" for peer, sps in peers.items()),
            flush=True,
        )
        for precision, sps in rates.items():
            print(ratio_line(f"JAX {precision}", sps, peers), flush=True)


if __name__ == "__main__":
    main()
