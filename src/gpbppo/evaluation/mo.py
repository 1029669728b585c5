"""MORL-Baselines' evaluation protocol on MO-Gymnasium environments, for any trained policy.

The protocol (``morl_baselines.common.evaluation``): equally spaced preferences on the simplex
(MORL-Baselines' "equally spaced weights": pymoo's Riesz s-energy directions, seed 42), a few
greedy episodes per preference on the MO-Gymnasium environment, the mean discounted vector
return per preference as that preference's point of the front, then the hypervolume of the
front above a reference point and the expected utility (EUM) over the same preferences.
``evaluate_front`` runs it for a ``Policy`` with all preferences stepped together (one batched
forward per step); any agent with MORL-Baselines' ``eval(obs, w)`` can be run through
``evaluate_agent`` the same way, one preference at a time. The episodes are
``evaluation.host_episodes``' loop.

Where MO-Gymnasium knows the environment's Pareto front (``known_front``), the metrics are
also reported as fractions of the front's own hypervolume and EUM: the ceiling.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gpbppo.evaluation.host_episodes import run_host_episodes
from gpbppo.evaluation.metrics import cardinality, expected_utility, hypervolume

# the reference points the comparison uses (below every achievable discounted return)
REFERENCE_POINTS = {
    "deep-sea-treasure-v0": (0.0, -25.0),
    "resource-gathering-v0": (-1.0, -1.0, -1.0),
    "four-room-v0": (-1.0, -1.0, -1.0),
    "minecart-v0": (-1.0, -1.0, -200.0),
    # MORL-Baselines' MuJoCo runs (openrlbenchmark, 2023): [-100, -100] for the 2-objective ids
    **{
        env_id: (-100.0, -100.0)
        for env_id in (
            "mo-halfcheetah-v4",
            "mo-halfcheetah-v5",
            "mo-hopper-2d-v4",
            "mo-hopper-2obj-v5",
            "mo-walker2d-v4",
            "mo-walker2d-v5",
            "mo-ant-2d-v4",
            "mo-ant-2obj-v5",
            "mo-swimmer-v4",
            "mo-swimmer-v5",
        )
    },
}


@lru_cache
def _energy_directions(num_objectives: int, count: int, seed: int) -> np.ndarray:
    from pymoo.util.ref_dirs import get_reference_directions

    return get_reference_directions("energy", num_objectives, count, seed=seed)


def equally_spaced_preferences(num_objectives: int, count: int, seed: int = 42) -> np.ndarray:
    """``(count, K)`` preferences spread evenly over the simplex, as MORL-Baselines draws its
    "equally spaced weights"."""
    if count < num_objectives:  # pymoo's energy method needs at least K points
        raise ValueError(
            f"count must be >= the number of objectives ({num_objectives}), got {count}"
        )
    return np.array(_energy_directions(num_objectives, count, seed), np.float32)


# MORL-Baselines' name, used in the README and docs/mo-gymnasium.md
equally_spaced_weights = equally_spaced_preferences

# MORL-Baselines' EUM is over this many equally spaced weights, whatever weights made the front
# (its multi-policy agents' ``train(num_eval_weights_for_eval=50)``, passed on as
# ``common.evaluation.log_all_multi_policy_metrics(n_sample_weights=...)``)
MORL_BASELINES_EUM_WEIGHTS = 50


def morl_baselines_eum_preferences(num_objectives: int) -> np.ndarray:
    """``(50, K)``: the equally spaced preferences MORL-Baselines takes the EUM over."""
    return equally_spaced_preferences(num_objectives, MORL_BASELINES_EUM_WEIGHTS)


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
    """Per-preference mean vector returns of a policy.

    Attributes:
        env_id: the MO-Gymnasium environment evaluated.
        preferences: ``(W, K)`` the evaluated preferences.
        objective_returns: ``(W, K)`` mean undiscounted sum of reward vectors per preference.
        discounted_objective_returns: ``(W, K)`` mean ``sum_t gamma^t r_t``: the front.
        gamma, episodes: the discount and the episodes per preference.
        wall_s: the seconds the episodes took.
    """

    env_id: str
    preferences: np.ndarray
    objective_returns: np.ndarray
    discounted_objective_returns: np.ndarray
    gamma: float
    episodes: int
    wall_s: float

    # the names before issue 16's vocabulary, which the CLI, benchmarks and scripts still use
    @property
    def weights(self) -> np.ndarray:
        """Alias of ``preferences``."""
        return self.preferences

    @property
    def returns(self) -> np.ndarray:
        """Alias of ``objective_returns``."""
        return self.objective_returns

    @property
    def discounted(self) -> np.ndarray:
        """Alias of ``discounted_objective_returns``."""
        return self.discounted_objective_returns

    def metrics(
        self,
        reference,
        front: np.ndarray | None = None,
        eum_preferences: np.ndarray | None = None,
    ) -> dict:
        """Hypervolume above ``reference``, EUM over ``eum_preferences`` (default: the
        evaluated preferences; MORL-Baselines uses 50 equally spaced ones) and cardinality of
        the discounted front; with the known ``front``, HV and EUM also as fractions of the
        front's."""
        reference = np.asarray(reference, float)
        eum_preferences = (
            self.preferences if eum_preferences is None else np.asarray(eum_preferences, float)
        )
        points = self.discounted_objective_returns
        out = {
            "eval/hypervolume": hypervolume(points, reference),
            "eval/eum": expected_utility(points, eum_preferences),
            "eval/cardinality": cardinality(points),
        }
        if front is not None:
            out["front/hypervolume"] = hypervolume(front, reference)
            out["front/eum"] = expected_utility(front, eum_preferences)
            out["eval/hypervolume_fraction"] = out["eval/hypervolume"] / out["front/hypervolume"]
            out["eval/eum_fraction"] = out["eval/eum"] / out["front/eum"]
        return out

    def table(self) -> list[dict]:
        """The front per evaluated preference, one row each: ``preference (K,)``,
        ``return (K,)`` (undiscounted mean) and ``discounted_return (K,)`` (the front's point),
        as lists (``results_io.write_csv`` expands them to ``preference_0, ...``)."""
        return [
            {
                "preference": [float(v) for v in w],
                "return": [float(v) for v in ret],
                "discounted_return": [float(v) for v in disc],
            }
            for w, ret, disc in zip(
                self.preferences,
                self.objective_returns,
                self.discounted_objective_returns,
                strict=True,
            )
        ]


def _evaluate_on_host(
    act,
    env_id: str,
    preferences: np.ndarray,
    episodes: int,
    gamma: float,
    seed: int,
    progress: bool,
) -> FrontEvaluation:
    """``act(obs (W, D), preferences (W, K)) -> actions (W,)`` for ``episodes`` rounds on
    ``W`` copies of MO-Gymnasium's ``env_id``, every preference's copy stepped together."""
    import time

    from gpbppo.envs.mo_gym import HostVectorEnv, host_spec

    start = time.perf_counter()
    # some environments (minecart) draw from NumPy's global generator, also when built:
    # seeded here, and the caller's state restored at the end
    global_state = np.random.get_state()
    np.random.seed(seed)
    envs = HostVectorEnv(host_spec(env_id), len(preferences))
    try:
        returns = run_host_episodes(envs, act, preferences, episodes, gamma, seed, progress)
    finally:
        envs.close()
        np.random.set_state(global_state)
    return FrontEvaluation(
        env_id,
        preferences,
        returns.objective_returns,
        returns.discounted_objective_returns,
        gamma,
        episodes,
        time.perf_counter() - start,
    )


def evaluate_front(
    policy,
    preferences: np.ndarray,
    episodes: int = 5,
    gamma: float = 0.99,
    seed: int = 0,
    progress: bool = True,
) -> FrontEvaluation:
    """MORL-Baselines' protocol for a ``Policy`` on its MO-Gymnasium environment (the JAX
    ports are evaluated on MO-Gymnasium's originals): greedy actions, ``episodes`` per
    preference of ``preferences (W, K)``, discount ``gamma``."""
    preferences = np.asarray(preferences, np.float32)
    policy.check_preference(preferences)  # once: the steps below reuse these preferences

    def act(obs, w):
        return np.asarray(policy.greedy(obs, w))  # (W,) or (W, A): the distribution's mode

    return _evaluate_on_host(act, policy.env_id, preferences, episodes, gamma, seed, progress)


def evaluate_agent(
    agent,
    env_id: str,
    preferences: np.ndarray,
    episodes: int = 5,
    gamma: float = 0.99,
    seed: int = 0,
    progress: bool = True,
) -> FrontEvaluation:
    """The same protocol for any agent with MORL-Baselines' ``agent.eval(obs, w) -> action``
    (one observation at a time), e.g. MORL-Baselines' own ``Envelope``."""

    def act(obs, w):
        return np.array([agent.eval(o, wi) for o, wi in zip(obs, w, strict=True)])

    preferences = np.asarray(preferences, np.float32)
    return _evaluate_on_host(act, env_id, preferences, episodes, gamma, seed, progress)


def reference_point(env_id: str) -> np.ndarray:
    """The hypervolume reference point for ``env_id``: ``REFERENCE_POINTS`` where stated, the
    origin for the gathering grids (rewards are counts), else the reward space's lower bound
    times the time limit (below any episode's return)."""
    from gpbppo.envs.registry import env_kind, make

    if env_id in REFERENCE_POINTS:
        return np.asarray(REFERENCE_POINTS[env_id], float)
    if env_kind(env_id).gathering:
        return np.zeros(make(env_id)[0].num_objectives)
    import mo_gymnasium

    env = mo_gymnasium.make(env_id)
    try:
        low = np.minimum(np.asarray(env.unwrapped.reward_space.low, float), 0.0)
        steps = (env.spec.max_episode_steps if env.spec else None) or 1000
        return low * steps - 1e-6
    finally:
        env.close()


def training_metrics(policy, preferences: np.ndarray, episodes: int, seed: int) -> dict:
    """``eval/hypervolume``, ``eval/eum`` (and ``eval/cardinality``) of ``policy`` at
    ``preferences (W, K)``, as logged during training: on the gathering grids the JAX
    evaluation's mean objective rewards (the thesis' undiscounted protocol); on MO-Gymnasium
    environments MORL-Baselines' protocol with the policy's own discount."""
    preferences = np.asarray(preferences, np.float32)
    reference = reference_point(policy.env_id)
    if policy.env_kind.gathering:
        import time

        import jax

        from gpbppo.evaluation.rollout import evaluate

        start = time.perf_counter()
        results = evaluate(policy, preferences, episodes, jax.random.PRNGKey(seed))
        points = results.objective_rewards.mean(1)  # undiscounted: the front is gamma 1
        front = FrontEvaluation(
            policy.env_id, preferences, points, points, 1.0, episodes, time.perf_counter() - start
        )
        return front.metrics(reference)
    front = evaluate_front(policy, preferences, episodes, policy.gamma, seed, progress=False)
    return front.metrics(reference)


def training_evaluation(count: int, episodes: int):
    """The in-training evaluation ``training.train(..., evaluate=)`` takes: ``evaluate(policy,
    seed) -> training_metrics(...)`` at ``count`` equally spaced preferences, ``episodes``
    episodes each (``gpbppo train --eval-weights COUNT --eval-episodes EPISODES``)."""

    def evaluate(policy, seed: int) -> dict:
        preferences = equally_spaced_preferences(policy.num_objectives, count)
        return training_metrics(policy, preferences, episodes, seed=seed)

    return evaluate
