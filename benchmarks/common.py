"""Shared helpers of the benchmark scripts: timing, the machine line, the fp32 and bf16 matmul
peaks.

Every script imports this module from its own folder (``benchmarks/`` is not a package).
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp

PEERS = Path(__file__).resolve().parent / "peers"


def best_time(fn: Callable[[], object], repeats: int = 3) -> float:
    """Seconds of the fastest of ``repeats`` calls of ``fn`` (which must block on its result)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def machine() -> str:
    """One line naming the machine (its CPU model where /proc/cpuinfo names it) and the JAX
    backend the figures come from."""
    device = jax.devices()[0]
    kind = getattr(device, "device_kind", device.platform)
    return (
        f"{cpu_model()} ({platform.machine()}), {os.cpu_count()} CPU cores, jax {jax.__version__} "
        f"{device.platform} ({kind}), python {platform.python_version()}; "
        f"CPU bf16 matrix units: {cpu_features()}"
    )


PEAK_PRECISIONS = ("float32", "bf16")


def matmul_peak(
    sizes: tuple[int, ...] = (1024, 2048, 3072), repeats: int = 5, precision: str = "float32"
) -> float:
    """Measured matmul rate in GFLOP/s: the best over square sizes of ``jnp.dot``.

    ``precision="bf16"``: bf16 operands with fp32 accumulation and result
    (``preferred_element_type=float32``), the contraction of the bf16 network
    (``gpbppo.mixed_precision``); on CPUs with AMX / AVX-512 BF16 it is the machine's limit.
    """
    if precision not in PEAK_PRECISIONS:
        raise ValueError(
            f"precision must be one of {', '.join(PEAK_PRECISIONS)}, got {precision!r}"
        )
    operand = jnp.float32 if precision == "float32" else jnp.bfloat16
    dot = jax.jit(lambda a, b: jnp.dot(a, b, preferred_element_type=jnp.float32))
    best = 0.0
    for n in sizes:
        a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32).astype(operand)
        b = jax.random.normal(jax.random.PRNGKey(1), (n, n), jnp.float32).astype(operand)
        dot(a, b).block_until_ready()
        seconds = best_time(lambda: dot(a, b).block_until_ready(), repeats)  # noqa: B023
        best = max(best, 2 * n**3 / seconds / 1e9)
    return best


def import_peers():
    """Put ``benchmarks/peers`` on ``sys.path`` (the PyTorch reference lives there)."""
    if str(PEERS) not in sys.path:
        sys.path.insert(0, str(PEERS))


def print_peak() -> float:
    """Measure and print the fp32 matmul peak; returns it in GFLOP/s."""
    peak = matmul_peak()
    print(f"fp32 matmul peak (jnp.dot, square 1024-3072): {peak:,.0f} GFLOP/s")
    return peak


def print_peaks() -> dict[str, float]:
    """Measure and print the fp32 and the bf16-operand / fp32-accumulate matmul peaks;
    returns ``{"float32": GFLOP/s, "bf16": GFLOP/s}``."""
    peaks = {precision: matmul_peak(precision=precision) for precision in PEAK_PRECISIONS}
    print(
        f"matmul peaks (jnp.dot, square 1024-3072): fp32 {peaks['float32']:,.0f} GFLOP/s; "
        f"bf16 operands, fp32 accumulation {peaks['bf16']:,.0f} GFLOP/s "
        f"({peaks['bf16'] / peaks['float32']:.2f}x)"
    )
    return peaks


def load_average() -> str:
    """The 1-, 5- and 15-minute load averages, for the line beside a figure: on a shared
    machine a figure counts only from a quiet run."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (``"unknown CPU"`` where there is none): the
    machine differs between sessions, and so do its figures."""
    try:
        return next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        return "unknown CPU"


def cpu_features() -> str:
    """The CPU's bf16 matrix features (``amx_bf16``, ``amx_tile``, ``avx512_bf16``) as listed
    in /proc/cpuinfo, or ``"none"``: whether the bf16 peak can exceed the fp32 one at all."""
    try:
        flags = next(
            line.split(":", 1)[1].split()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("flags")
        )
    except (OSError, StopIteration):
        return "unknown (no /proc/cpuinfo)"
    found = [f for f in ("amx_bf16", "amx_tile", "avx512_bf16") if f in flags]
    return ", ".join(found) or "none"


def torch_peer(skip: bool):
    """The PyTorch reference module ``peers/torch_ppo`` (its version and threads printed), or
    ``None`` when ``skip`` or when torch is not installed (said once)."""
    if skip:
        return None
    if not torch_available():
        print("torch not installed (pip install torch==2.13.0): JAX figures only")
        return None
    import_peers()
    import torch
    import torch_ppo

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    return torch_ppo


def torch_available() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def _flops(fn: Callable, *args) -> float:
    """FLOPs of one call of ``fn(*args)`` from XLA's cost analysis of the compiled program."""
    analysis = jax.jit(fn).lower(*args).compile().cost_analysis()
    if isinstance(analysis, list):  # older jax returns one dict per device
        analysis = analysis[0]
    return float(analysis["flops"])


def training_flops_per_step(ppo, runner) -> float:
    """FLOPs per environment step of one PPO update, from XLA's cost analysis.

    XLA counts a loop body once, so the update is costed from its loop-free parts: the
    rollout step (policy forward + env step) ``num_steps`` times, the bootstrap value pass
    over the rollout, and the minibatch gradient step ``num_epochs * num_minibatches`` times.
    """
    from gpbppo.ppo.state import Minibatch

    c = ppo.config
    k = ppo.env.num_objectives
    rollout = _flops(lambda r: ppo._env_step(r, None), runner)
    obs = jnp.zeros((c.batch_size, *ppo.env.observation_shape), jnp.float32)
    prefs = jnp.full((c.batch_size, k), 1.0 / k, jnp.float32)
    values = _flops(lambda p, o, w: ppo.network.apply(p, o, w), runner.params, obs, prefs)
    m = c.minibatch_size
    minibatch = Minibatch(
        obs=obs[:m],
        action=jnp.zeros((m,), jnp.int32),
        log_prob=jnp.zeros((m,), jnp.float32),
        preference=prefs[:m],
        advantage=jnp.zeros((m,), jnp.float32),
        target=jnp.zeros((m, k), jnp.float32),
    )
    step = _flops(ppo.minibatch_step, (runner.params, runner.opt_state), minibatch)
    per_update = c.num_steps * rollout + values + c.num_epochs * c.num_minibatches * step
    return per_update / c.batch_size


def training_throughput(config, updates: int, repeats: int = 3) -> tuple[float, float, float]:
    """``(steps/s, seconds of the first call incl. compile, FLOPs per step)`` of GPB PPO trained
    with ``config`` (a ``PPOConfig``): the best of ``repeats`` timed calls of ``updates``
    updates each, after one untimed call that compiles."""
    from gpbppo.ppo import PPO

    ppo = PPO.create(config)
    state = {"runner": ppo.init(jax.random.PRNGKey(0))}

    def call():
        state["runner"], _ = ppo.run(state["runner"], updates)
        jax.block_until_ready(state["runner"].params)

    start = time.perf_counter()
    call()
    compile_s = time.perf_counter() - start
    seconds = best_time(call, repeats)
    flops = training_flops_per_step(ppo, state["runner"])
    return updates * config.batch_size / seconds, compile_s, flops


def compare_training(env_ids, variants: dict, base: str, steps_per_call, repeats: int) -> None:
    """Print the training steps/s of each of ``variants`` (``{name: (preset, {field: value})}``)
    on each environment, then each one's ratio to ``variants[base]`` in the same invocation.
    ``steps_per_call(config)``: the updates of one timed call (``training_throughput``)."""
    from gpbppo.ppo import PPOConfig

    for env_id in env_ids:
        rates = {}
        for name, (preset, changes) in variants.items():
            config = PPOConfig.from_preset(preset, env_id=env_id, **changes)
            updates = steps_per_call(config)
            sps, compile_s, flops = training_throughput(config, updates, repeats)
            rates[name] = sps
            print(
                f"{env_id} {name}: {sps:,.0f} steps/s ({updates} updates of {config.batch_size}; "
                f"first call {compile_s:.1f}s); {flops / 1e6:.1f} MFLOP/step",
                flush=True,
            )
        print(
            f"  {env_id} ratio to {base}: "
            + "; ".join(f"{name} {sps / rates[base]:.2f}x" for name, sps in rates.items()),
            flush=True,
        )
