"""A policy's return against the optimum of the very episodes it played (docs/spec.md §5.3).

The ceilings of docs/spec.md §5.2 were averaged over other layouts than the ones an
evaluation plays, so a policy's mean return over them mixes its quality with the luck of its
layouts. Here each episode a policy played is paired with the exact optimum of the same layout
(``optimum.optimum_of_episodes`` on the evaluation's own reset keys), and the quality measure
is the **paired fraction of the optimum**: the ratio of the mean return to the mean optimum
over those episodes, with its delta-method standard error (``paired_fraction``).

Why the ratio of means and not the mean of per-episode ratios: an episode's optimum can be 0
(no item of positive weight within reach: a zero weight, a walled-in agent, a layout of one's
own), where its ratio is undefined; and the ratio of means is the fraction of everything the
optimal policy would have collected over these episodes that the policy collected, the figure
"mean return / mean optimum" states. On the gathering grids, an episode's summed reward vector
counts the items of each objective it collected (each collect yields ``e_k``), so its mean
over episodes is the mean number of items per objective.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np

from gpbppo.evaluation.optimum import OptimalPlans, evaluation_reset_keys, optimum_of_episodes
from gpbppo.evaluation.rollout import EpisodeResults
from gpbppo.policy import Policy


@dataclass(frozen=True)
class PairedFraction:
    """The paired fraction of the optimum per preference.

    Attributes:
        fraction: ``(P,)`` ``mean_e returns[p, e] / mean_e optima[p, e]``; NaN where every
            optimum of the row is 0.
        std_error: ``(P,)`` its delta-method standard error; NaN with fewer than 2 episodes or
            where the fraction is NaN.
    """

    fraction: np.ndarray
    std_error: np.ndarray


def paired_fraction(returns: np.ndarray, optima: np.ndarray) -> PairedFraction:
    """The ratio-of-means fraction of the optimum reached, per row, with its standard error.

    Args:
        returns: ``(P, E)`` the policy's return of each episode (``(E,)`` for one row).
        optima: ``(P, E)`` the optimum of the same episodes, paired element by element.

    Estimator: for a row of ``n`` pairs ``(y_e, x_e)`` (return, optimum), ``R = mean(y) /
    mean(x)``. Its standard error is the delta method's (the classical ratio estimator's):
    ``se(R) = sqrt(sum_e (y_e - R x_e)^2 / (n (n - 1))) / mean(x)``, i.e. the standard error of
    the mean of the residuals ``d_e = y_e - R x_e`` divided by ``mean(x)``. Pairing is what
    makes it small: the layout-to-layout spread that ``y`` and ``x`` share cancels in ``d``.
    """
    y = np.atleast_2d(np.asarray(returns, np.float64))
    x = np.atleast_2d(np.asarray(optima, np.float64))
    if y.shape != x.shape:
        raise ValueError(f"returns {y.shape} and optima {x.shape} must pair episode by episode")
    n = y.shape[1]
    x_mean = x.mean(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(x_mean > 0, y.mean(1) / x_mean, np.nan)
        residuals = y - ratio[:, None] * x  # (P, E)
        if n > 1:
            se = np.sqrt((residuals**2).sum(1) / (n * (n - 1))) / x_mean
        else:
            se = np.full(len(ratio), np.nan)
    se = np.where(np.isnan(ratio), np.nan, se)
    return PairedFraction(fraction=ratio, std_error=se)


def evaluation_optimum(
    policy: Policy,
    results: EpisodeResults,
    key: jax.Array,
    first_index: int = 0,
    horizon: int | None = None,
    gamma: float | None = None,
    horizon_terminal: bool = False,
) -> OptimalPlans | None:
    """The optimum of the episodes ``evaluate(policy, results.preferences, E, key,
    first_index=first_index, horizon=horizon)`` played, with leading shape ``(P, E)``; None
    for an environment other than the gathering grids, where no exact optimum is defined.

    ``key``, ``first_index`` and ``horizon`` must be the evaluation's own: they fix its layouts.
    With ``gamma``, the plans are those of the thesis' objective at that discount (with
    ``horizon_terminal``, of the discounted return within the horizon: a run that observes
    time) and their returns within the horizon (``optimum.optimal_plans``).
    """
    if not policy.env_kind.gathering:
        return None
    num_preferences, num_episodes = results.returns.shape
    keys = evaluation_reset_keys(key, num_preferences, num_episodes, first_index)
    return optimum_of_episodes(
        policy.env,
        policy.env_params,
        keys,
        results.preferences[:, None, :],
        horizon,
        gamma=gamma,
        horizon_terminal=horizon_terminal,
    )


# a return within this of its episode's optimum counts as reaching it: the policy's return
# sums float32 rewards over a few dozen steps (off by ~1e-6), the optimum is float64
OPTIMAL_TOLERANCE = 1e-4


def _number(value) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    value = float(value)
    return value if np.isfinite(value) else None


def paired_summary(
    results: EpisodeResults, optimum: OptimalPlans, discounted: OptimalPlans | None = None
) -> list[dict]:
    """Per preference: the optimum of the policy's own episodes and the fraction of it reached.

    Each row: ``preference`` (as in ``EpisodeResults.summary``), ``optimum_mean``, ``optimum_std`` (over the episodes), ``fraction_of_optimum``
    and ``fraction_of_optimum_se`` (``paired_fraction``; None where undefined), ``items_mean``
    ``(K,)`` the mean items of each objective the policy collected (its mean reward vector),
    ``optimum_items_mean`` ``(K,)`` those of the optimal plans, and ``optimal_share``: the share
    of episodes whose return reached their own optimum (within ``OPTIMAL_TOLERANCE``), which
    tells a policy that is a little short everywhere from one that fails a few episodes badly.
    Where ``results`` holds them, ``items_to_last_gain_mean`` ``(K,)``: the mean items of each
    objective the policy collected up to its last item of value
    (``EpisodeResults.rewards_to_last_gain``), the count to set beside ``optimum_items_mean``
    (an optimal plan ends at its last item of value): at a preference with a weight of 0,
    that objective's entry is the worthless items collected on the way.

    With ``discounted`` (the plans of the thesis' objective on the same episodes,
    ``evaluation_optimum(..., gamma=)``), also ``discounted_optimum_mean`` (what they return),
    ``discounted_optimum_fraction`` (their paired fraction of the optimum: that objective's
    cap) and ``fraction_of_discounted_optimum`` ± ``_se`` (the policy's paired fraction of
    them: how close it came to the best its training objective allows).
    """
    if optimum.returns.shape != results.returns.shape:
        raise ValueError(
            f"optimum of {optimum.returns.shape} episodes for results of {results.returns.shape}"
        )
    paired = paired_fraction(results.returns, optimum.returns)
    reached = results.returns >= optimum.returns - OPTIMAL_TOLERANCE  # (P, E)
    if discounted is not None:
        if discounted.returns.shape != results.returns.shape:
            raise ValueError(
                f"discounted plans of {discounted.returns.shape} episodes for results of "
                f"{results.returns.shape}"
            )
        cap = paired_fraction(discounted.returns, optimum.returns)
        own = paired_fraction(results.returns, discounted.returns)
    rows = []
    for p in range(len(results.preferences)):
        rows.append(
            {
                "preference": [round(float(v), 6) for v in results.preferences[p]],
                "optimum_mean": float(optimum.returns[p].mean()),
                "optimum_std": float(optimum.returns[p].std()),
                "fraction_of_optimum": _number(paired.fraction[p]),
                "fraction_of_optimum_se": _number(paired.std_error[p]),
                "items_mean": [float(v) for v in results.objective_rewards[p].mean(0)],
                "optimum_items_mean": [float(v) for v in optimum.objective_counts[p].mean(0)],
                "optimal_share": float(reached[p].mean()),
            }
        )
        if results.rewards_to_last_gain is not None:
            rows[-1]["items_to_last_gain_mean"] = [
                float(v) for v in results.rewards_to_last_gain[p].mean(0)
            ]
        if discounted is not None:
            rows[-1].update(
                {
                    "discounted_optimum_mean": float(discounted.returns[p].mean()),
                    "discounted_optimum_fraction": _number(cap.fraction[p]),
                    "fraction_of_discounted_optimum": _number(own.fraction[p]),
                    "fraction_of_discounted_optimum_se": _number(own.std_error[p]),
                }
            )
    return rows
