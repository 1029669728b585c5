"""MORL-Baselines' evaluation protocol on MO-Gymnasium environments, for any trained policy.

The protocol (``morl_baselines.common.evaluation``): equally spaced weights on the simplex
(pymoo's Riesz s-energy directions, seed 42), a few greedy episodes per weight on the
MO-Gymnasium environment, the mean discounted vector return per weight as that weight's point
of the front, then the hypervolume of the front above a reference point and the expected
utility (EUM) over the same weights. ``evaluate_front`` runs it for a ``Policy`` with all
weights stepped together (one batched forward per step); any agent with MORL-Baselines'
``eval(obs, w)`` can be run through ``evaluate_agent`` the same way, one weight at a time.

Where MO-Gymnasium knows the environment's Pareto front (``known_front``), the metrics are
also reported as fractions of the front's own hypervolume and EUM: the ceiling.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from tqdm.auto import tqdm

from gpbppo.evaluation.metrics import cardinality, expected_utility, hypervolume

# the reference points the comparison uses (below every achievable discounted return)
REFERENCE_POINTS = {
    "deep-sea-treasure-v0": (0.0, -25.0),
    "resource-gathering-v0": (-1.0, -1.0, -1.0),
    "four-room-v0": (-1.0, -1.0, -1.0),
    "minecart-v0": (-1.0, -1.0, -200.0),
}


@lru_cache
def _energy_weights(num_objectives: int, count: int, seed: int) -> np.ndarray:
    from pymoo.util.ref_dirs import get_reference_directions

    return get_reference_directions("energy", num_objectives, count, seed=seed)


def equally_spaced_weights(num_objectives: int, count: int, seed: int = 42) -> np.ndarray:
    """``(count, K)`` weights spread evenly over the simplex, as MORL-Baselines draws them."""
    if count < num_objectives:  # pymoo's energy method needs at least K points
        raise ValueError(
            f"count must be >= the number of objectives ({num_objectives}), got {count}"
        )
    return np.array(_energy_weights(num_objectives, count, seed), np.float32)


# environments whose MO-Gymnasium ``pareto_front`` is an upper bound to compare against: only
# deep-sea-treasure's (exact: deterministic). Not resource-gathering's: its three points are
# dominated by the safe path that takes both resources (gold via (0, 1), round the enemies to
# the gem; discounted about [0, 0.84, 0.84] at gamma 0.99). Not minecart's: MO-Gymnasium calls
# it approximate, and a trained policy exceeds it (at w = [0, 1, 0], 1.04 discounted ore 2
# against its best 0.92).
CEILING_FRONTS = ("deep-sea-treasure-v0",)


def known_front(env_id: str, gamma: float) -> np.ndarray | None:
    """``(P, K)`` the discounted Pareto front MO-Gymnasium gives for ``env_id`` where it is a
    ceiling (``CEILING_FRONTS``), else None."""
    import mo_gymnasium

    if env_id not in CEILING_FRONTS:
        return None
    env = mo_gymnasium.make(env_id)
    try:
        front = getattr(env.unwrapped, "pareto_front", None)
        return None if front is None else np.asarray(front(gamma=gamma), float)
    finally:
        env.close()


@dataclass(frozen=True)
class FrontEvaluation:
    """Per-weight mean returns of a policy: ``weights``, ``returns`` and ``discounted`` are
    ``(W, K)``; ``wall_s`` the seconds the episodes took."""

    env_id: str
    weights: np.ndarray
    returns: np.ndarray
    discounted: np.ndarray
    gamma: float
    episodes: int
    wall_s: float

    def metrics(
        self, reference, front: np.ndarray | None = None, eum_weights: np.ndarray | None = None
    ) -> dict:
        """Hypervolume above ``reference``, EUM over ``eum_weights`` (default: the evaluated
        weights; MORL-Baselines uses 50 equally spaced ones) and cardinality of the discounted
        front; with the known ``front``, HV and EUM also as fractions of the front's."""
        reference = np.asarray(reference, float)
        eum_weights = self.weights if eum_weights is None else np.asarray(eum_weights, float)
        out = {
            "eval/hypervolume": hypervolume(self.discounted, reference),
            "eval/eum": expected_utility(self.discounted, eum_weights),
            "eval/cardinality": cardinality(self.discounted),
        }
        if front is not None:
            out["front/hypervolume"] = hypervolume(front, reference)
            out["front/eum"] = expected_utility(front, eum_weights)
            out["eval/hypervolume_fraction"] = out["eval/hypervolume"] / out["front/hypervolume"]
            out["eval/eum_fraction"] = out["eval/eum"] / out["front/eum"]
        return out


def _run_episodes(
    act, env_id: str, weights: np.ndarray, episodes: int, gamma: float, seed: int, progress: bool
) -> FrontEvaluation:
    """Mean undiscounted and discounted returns ``(W, K)`` of ``act(obs (W, D), weights (W,
    K)) -> actions (W,)``: ``episodes`` rounds, every weight's env stepped together."""
    import time

    from gpbppo.envs.mo_gym import HostVectorEnv, host_spec

    start = time.perf_counter()
    # some environments (minecart) draw from NumPy's global generator, also when built:
    # seeded here, and the caller's state restored at the end
    global_state = np.random.get_state()
    np.random.seed(seed)
    spec = host_spec(env_id)
    envs = HostVectorEnv(spec, len(weights))
    total = np.zeros((len(weights), spec.num_objectives))
    discounted = np.zeros_like(total)
    try:
        obs, _ = envs.reset(seed=seed)
        for _ in tqdm(range(episodes), desc="evaluate", disable=not progress, leave=False):
            active = np.ones(len(weights), bool)
            scale = np.ones(len(weights))
            while active.any():
                obs, reward, terminated, truncated, _ = envs.step(act(obs, weights))
                total[active] += reward[active]
                discounted[active] += scale[active, None] * reward[active]
                scale *= gamma
                active &= ~(terminated | truncated)
            # envs that ended early are some steps into a new episode: restart them all
            obs, _ = envs.reset()
    finally:
        envs.close()
        np.random.set_state(global_state)
    return FrontEvaluation(
        env_id,
        weights,
        total / episodes,
        discounted / episodes,
        gamma,
        episodes,
        time.perf_counter() - start,
    )


def evaluate_front(
    policy,
    weights: np.ndarray,
    episodes: int = 5,
    gamma: float = 0.99,
    seed: int = 0,
    progress: bool = True,
) -> FrontEvaluation:
    """MORL-Baselines' protocol for a ``Policy`` on its MO-Gymnasium environment (the JAX
    ports are evaluated on MO-Gymnasium's originals): greedy actions, ``episodes`` per
    weight, discount ``gamma``."""
    import jax.numpy as jnp

    weights = np.asarray(weights, np.float32)
    policy.check_preference(weights)

    def act(obs, w):
        return np.asarray(jnp.argmax(policy.logits(obs, w), axis=-1))

    return _run_episodes(act, policy.env_id, weights, episodes, gamma, seed, progress)


def evaluate_agent(
    agent,
    env_id: str,
    weights: np.ndarray,
    episodes: int = 5,
    gamma: float = 0.99,
    seed: int = 0,
    progress: bool = True,
) -> FrontEvaluation:
    """The same protocol for any agent with MORL-Baselines' ``agent.eval(obs, w) -> action``
    (one observation at a time), e.g. MORL-Baselines' own ``Envelope``."""

    def act(obs, w):
        return np.array([agent.eval(o, wi) for o, wi in zip(obs, w, strict=True)])

    weights = np.asarray(weights, np.float32)
    return _run_episodes(act, env_id, weights, episodes, gamma, seed, progress)


def reference_point(env_id: str) -> np.ndarray:
    """The hypervolume reference point for ``env_id``: ``REFERENCE_POINTS`` where stated, the
    origin for the gathering grids (rewards are counts), else the reward space's lower bound
    times the time limit (below any episode's return)."""
    from gpbppo.envs.registry import is_gathering, make

    if env_id in REFERENCE_POINTS:
        return np.asarray(REFERENCE_POINTS[env_id], float)
    if is_gathering(env_id):
        return np.zeros(make(env_id)[0].num_objectives)
    import mo_gymnasium

    env = mo_gymnasium.make(env_id)
    try:
        low = np.minimum(np.asarray(env.unwrapped.reward_space.low, float), 0.0)
        steps = (env.spec.max_episode_steps if env.spec else None) or 1000
        return low * steps - 1e-6
    finally:
        env.close()


def training_metrics(policy, weights: np.ndarray, episodes: int, seed: int) -> dict:
    """``eval/hypervolume``, ``eval/eum`` (and ``eval/cardinality``) of ``policy`` at
    ``weights``, as logged during training: on the gathering grids the JAX evaluation's mean
    objective rewards (the thesis' undiscounted protocol); on MO-Gymnasium environments
    MORL-Baselines' protocol with the policy's own discount."""
    from gpbppo.envs.registry import is_gathering

    weights = np.asarray(weights, np.float32)
    reference = reference_point(policy.env_id)
    if is_gathering(policy.env_id):
        import time

        import jax

        from gpbppo.evaluation.rollout import evaluate

        start = time.perf_counter()
        results = evaluate(policy, weights, episodes, jax.random.PRNGKey(seed))
        points = results.objective_rewards.mean(1)  # undiscounted: the front is gamma 1
        front = FrontEvaluation(
            policy.env_id, weights, points, points, 1.0, episodes, time.perf_counter() - start
        )
        return front.metrics(reference)
    front = evaluate_front(policy, weights, episodes, policy.gamma, seed, progress=False)
    return front.metrics(reference)
