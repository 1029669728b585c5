"""Aligning one preference-conditioned policy with several experts at once.

Each expert has a preference (given, or inferred from its demonstrations) and optionally a
scope: a window of time steps ``[start, stop)`` or a region of the grid. The experts that
apply at a step (or in a region) are combined into one preference by a rule:

- ``"mean"``: their preferences' mean, weighted by each expert's importance;
- ``"maxmin"`` ("no expert left behind"): the preference on the policy's front whose worst
  scalarised outcome over those experts is largest, ``argmax_w min_i w_i . F(w)``, where
  ``F(w)`` is the policy's mean objective reward vector at ``w`` (measured over a grid).

Experts without a scope apply everywhere. A time-scoped alignment is a preference schedule
(the agent follows it as in the time-shift protocol); a region-scoped one sets the regions'
preferences (the region-shift protocol, look-ahead ``L``). Each expert's own return is
``sum w_i . r_t`` over its scope, reported beside its *solo* return: what it gets when its
scope (for an unscoped expert, the whole episode) follows its preference alone and the rest
stays aligned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from gpbppo.alignment.demos import load_demonstrations
from gpbppo.alignment.infer import infer_preference
from gpbppo.bounded_io import read_json
from gpbppo.choices import check_choice
from gpbppo.evaluation.rollout import evaluate
from gpbppo.evaluation.scenarios import region_shift_episodes, time_shift_rewards
from gpbppo.policy import Policy
from gpbppo.preferences import format_preference, scalarize, simplex_grid, validate_preference

RULES = ("mean", "maxmin")
# the fields of an expert in an experts file
EXPERT_FIELDS = ("name", "preference", "demos", "importance", "steps", "region")
EXPERTS_MAX_BYTES = 64 << 20  # an experts file lists experts, never data


@dataclass(frozen=True)
class Expert:
    """One expert: a preference ``(K,)``, an importance (its weight in ``"mean"``), and an
    optional scope.

    ``steps = (start, stop)`` scopes it to time steps ``start <= t < stop``; ``region = r`` to
    the cells of region ``r``; neither: everywhere. ``inferred`` holds the estimate's summary
    when the preference was inferred from demonstrations.
    """

    name: str
    preference: np.ndarray
    importance: float = 1.0
    steps: tuple[int, int] | None = None
    region: int | None = None
    inferred: dict | None = field(default=None, compare=False)

    @property
    def scope(self) -> str:
        if self.steps is not None:
            return f"steps {self.steps[0]}-{self.steps[1] - 1}"
        if self.region is not None:
            return f"region {self.region}"
        return "everywhere"


def load_experts(path: str | Path, policy: Policy) -> list[Expert]:
    """Read an experts file (JSON) and infer the preferences given as demonstrations.

    Format: ``{"experts": [{"name": ..., "preference": [...] | "demos": "file.npz",
    "importance": 1.0, "steps": [start, stop] | "region": r}, ...]}``; ``demos`` paths are
    relative to the experts file. ``"weight"``, the importance's name in older files, is read
    as ``"importance"``.
    """
    path = Path(path)
    # bounded (size, nesting, integer length): one line for a hostile or broken file
    data = read_json(path, "experts file", EXPERTS_MAX_BYTES)
    entries = data.get("experts") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f'{path}: expected {{"experts": [ ... ]}} with at least one expert')
    experts = []
    for i, entry in enumerate(entries):
        where = f"{path}: expert {i}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where} must be an object")
        unknown = set(entry) - {*EXPERT_FIELDS, "weight"}
        if unknown:
            raise ValueError(f"{where} has unknown field(s) {', '.join(sorted(unknown))}")
        if "weight" in entry:  # the older files' name
            if "importance" in entry:
                raise ValueError(f"{where} gives both 'importance' and 'weight' (its old name)")
            entry = {**entry, "importance": entry["weight"]}
        name = str(entry.get("name", f"expert-{i}"))
        inferred = None
        if ("preference" in entry) == ("demos" in entry):
            raise ValueError(f"{where} ({name}) needs exactly one of 'preference' or 'demos'")
        if "demos" in entry:
            if not isinstance(entry["demos"], str) or not entry["demos"].strip():
                raise ValueError(
                    f"{where} ({name}): 'demos' must be the name of a demonstrations file, "
                    f"got {entry['demos']!r}"
                )
            demos = load_demonstrations(path.parent / entry["demos"])
            estimate = infer_preference(policy, demos)
            preference, inferred = estimate.preference, estimate.to_dict()
        else:
            preference = entry["preference"]
        experts.append(
            make_expert(
                policy,
                name,
                preference,
                importance=entry.get("importance", 1.0),
                steps=entry.get("steps"),
                region=entry.get("region"),
                inferred=inferred,
            )
        )
    return experts


def make_expert(
    policy: Policy, name: str, preference, importance=1.0, steps=None, region=None, inferred=None
) -> Expert:
    """A validated ``Expert`` for ``policy``'s environment."""
    w = validate_preference(preference, policy.num_objectives, name=f"{name}: preference")
    try:
        importance = float(importance)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: importance must be a number, got {importance!r}") from err
    if not np.isfinite(importance) or importance <= 0:
        raise ValueError(f"{name}: importance must be positive, got {importance}")
    if steps is not None and region is not None:
        raise ValueError(f"{name}: give either 'steps' or 'region', not both")
    if steps is not None:
        horizon = int(policy.env_params.max_steps)
        ok = isinstance(steps, list | tuple) and len(steps) == 2
        ok = ok and all(isinstance(s, int) and not isinstance(s, bool) for s in steps)
        if not ok or not 0 <= steps[0] < steps[1] <= horizon:
            raise ValueError(
                f"{name}: steps must be [start, stop] integers with 0 <= start < stop <= "
                f"{horizon} (the horizon), got {steps!r}"
            )
        steps = (int(steps[0]), int(steps[1]))
    if region is not None:
        num_regions = int(policy.env_params.region_map.max()) + 1
        if isinstance(region, bool) or not isinstance(region, int):
            raise ValueError(f"{name}: region must be an integer, got {region!r}")
        if not 0 <= region < num_regions:
            raise ValueError(
                f"{name}: region must be in 0..{num_regions - 1} for {policy.env_id}, got {region}"
            )
    return Expert(name, w, importance, steps, region, inferred)


@dataclass(frozen=True)
class Front:
    """A policy's front measured over a grid: ``preferences (P, K)``, mean objective rewards
    ``objectives (P, K)``."""

    preferences: np.ndarray
    objectives: np.ndarray

    @classmethod
    def measure(
        cls, policy: Policy, episodes: int, key: jax.Array, step: float | None = None
    ) -> Front:
        """Evaluate ``policy`` on the simplex grid of ``step`` (default 0.01 for two
        objectives, 0.05 for more)."""
        k = policy.num_objectives
        step = (0.01 if k == 2 else 0.05) if step is None else step
        grid = simplex_grid(k, step)
        results = evaluate(policy, grid, episodes, key)
        return cls(grid, results.objective_rewards.mean(1))


def combine(experts: list[Expert], rule: str, front: Front | None = None) -> np.ndarray:
    """One preference ``(K,)`` for ``experts`` under ``rule`` (``front`` needed for maxmin)."""
    if not experts:
        raise ValueError("no experts to combine")
    check_choice(rule, RULES, "rule")
    prefs = np.stack([e.preference for e in experts]).astype(np.float64)  # (X, K)
    importance = np.asarray([e.importance for e in experts], np.float64)  # (X,)
    if rule == "mean":
        w = importance @ prefs / importance.sum()
        return (w / w.sum()).astype(np.float32)
    # maxmin
    if front is None:
        raise ValueError("the maxmin rule needs the policy's front")
    utilities = scalarize(front.objectives[:, None, :], prefs[None, :, :])  # (P, X)
    worst = utilities.min(1)
    # among near-ties of the worst case, the best importance-weighted mean utility
    near = worst >= worst.max() - 1e-9
    mean = utilities @ importance / importance.sum()
    best = int(np.argmax(np.where(near, mean, -np.inf)))
    return front.preferences[best].astype(np.float32)


@dataclass(frozen=True)
class Alignment:
    """The aligned behaviour and what each expert got.

    Attributes:
        rule: the combination rule.
        kind: ``"single"``, ``"time"`` or ``"region"``.
        preferences: ``(K,)`` the one preference (single), ``(T, K)`` the schedule (time) or
            ``(R, K)`` the regions' preferences (region).
        experts: one row per expert: name, preference, scope, importance, ``return_mean``,
            ``return_std``, ``solo_mean`` (its scope handed to it alone) and
            ``ratio = return_mean / solo_mean``.
        episodes: episodes per evaluation.
    """

    rule: str
    kind: str
    preferences: np.ndarray
    experts: list[dict]
    episodes: int

    def to_dict(self) -> dict:
        return {
            "rule": self.rule,
            "kind": self.kind,
            "preferences": np.round(self.preferences, 6).tolist(),
            "episodes": self.episodes,
            "experts": self.experts,
        }


def _kind(experts: list[Expert]) -> str:
    timed = any(e.steps is not None for e in experts)
    regional = any(e.region is not None for e in experts)
    if timed and regional:
        raise ValueError("experts scoped by time and by region cannot be mixed in one alignment")
    return "time" if timed else "region" if regional else "single"


def _time_mask(expert: Expert, horizon: int) -> np.ndarray:
    mask = np.ones(horizon, np.float32)
    if expert.steps is not None:
        mask[:] = 0.0
        mask[expert.steps[0] : expert.steps[1]] = 1.0
    return mask


def _solo(expert: Expert, prefs: np.ndarray, kind: str) -> np.ndarray:
    """The aligned preferences with ``expert``'s scope (everything, if unscoped) handed to
    ``expert`` alone."""
    solo = np.array(prefs, np.float32, copy=True)
    if kind == "time" and expert.steps is not None:
        solo[expert.steps[0] : expert.steps[1]] = expert.preference
    elif kind == "region" and expert.region is not None:
        solo[expert.region] = expert.preference
    else:
        solo[...] = expert.preference
    return solo


def align(
    policy: Policy,
    experts: list[Expert],
    rule: str = "mean",
    episodes: int = 500,
    seed: int = 0,
    front: Front | None = None,
    lookahead: int = 1,
    rollouts: int = 5,
    front_episodes: int = 100,
) -> Alignment:
    """Build the preference(s) the agent follows for ``experts`` and evaluate each expert's
    return over ``episodes`` episodes (all rules and the solo runs share the episode keys).

    ``front`` is measured when ``rule == "maxmin"`` and none is given, over ``front_episodes``
    episodes at each preference of the grid (``Front.measure`` with the key of ``seed + 1``, as
    ``gpbppo align --seed S --front-episodes F`` measures it). Region alignments act with
    ``lookahead`` steps of ``rollouts`` look-ahead rollouts (1: the current region's).
    """
    check_choice(rule, RULES, "rule")
    if not experts:
        raise ValueError("align needs at least one expert")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if front_episodes < 1:
        raise ValueError(f"front_episodes must be >= 1, got {front_episodes}")
    key = jax.random.PRNGKey(seed)
    if rule == "maxmin" and front is None:
        front = Front.measure(policy, front_episodes, jax.random.PRNGKey(seed + 1))
    kind = _kind(experts)
    horizon = int(policy.env_params.max_steps)
    everywhere = [e for e in experts if e.steps is None and e.region is None]

    def group_preference(scoped: list[Expert]) -> np.ndarray:
        group = everywhere + scoped
        return combine(group or experts, rule, front)

    if kind == "region":
        num_regions = int(policy.env_params.region_map.max()) + 1
        prefs = np.stack(
            [group_preference([e for e in experts if e.region == r]) for r in range(num_regions)]
        )

        def run(region_preferences):
            out = region_shift_episodes(
                policy.network,
                policy.params,
                policy.env,
                policy.env_params,
                region_preferences,
                combine(experts, "mean"),
                horizon,
                rollouts,
                lookahead,
                episodes,
                key,
            )
            return out.rewards, out.region_rewards

        def score(expert, rewards, region_rewards):
            got = region_rewards[:, expert.region] if expert.region is not None else rewards.sum(1)
            return scalarize(got, expert.preference)  # (E,)

    else:
        if kind == "time":
            prefs = np.stack(
                [
                    group_preference(
                        [e for e in experts if e.steps and e.steps[0] <= t < e.steps[1]]
                    )
                    for t in range(horizon)
                ]
            )
        else:
            prefs = group_preference([])
        params_stack = jax.tree.map(lambda p: p[None], policy.params)

        def run(schedule):
            schedule = np.broadcast_to(schedule, (horizon, policy.num_objectives))
            rewards, _ = time_shift_rewards(
                policy.network,
                params_stack,
                policy.env,
                policy.env_params,
                schedule,
                np.zeros(horizon, np.int32),
                episodes,
                key,
            )
            return rewards, None

        def score(expert, rewards, _):
            in_scope = (rewards * _time_mask(expert, horizon)[None, :, None]).sum(1)  # (E, K)
            return scalarize(in_scope, expert.preference)  # (E,)

    aligned = run(prefs)
    solo = {e.name: run(_solo(e, prefs, kind)) for e in experts}
    rows = []
    for e in experts:
        got = score(e, *aligned)
        alone = float(score(e, *solo[e.name]).mean())
        rows.append(
            {
                "name": e.name,
                "preference": [round(float(v), 6) for v in e.preference],
                "inferred": e.inferred is not None,
                "scope": e.scope,
                "importance": e.importance,
                "return_mean": float(got.mean()),
                "return_std": float(got.std()),
                "solo_mean": alone,
                "ratio": float(got.mean() / alone) if alone > 0 else float("nan"),
            }
        )
    return Alignment(rule, kind, np.asarray(prefs, np.float32), rows, episodes)


def describe_alignment(alignment: Alignment) -> list[str]:
    """Text lines: the preference(s) followed and each expert's return."""
    p = alignment.preferences
    if alignment.kind == "single":
        lines = [f"{alignment.rule}: the agent follows {format_preference(p)}"]
    elif alignment.kind == "region":
        lines = [
            f"{alignment.rule}: region preferences "
            + ", ".join(f"{r}: {format_preference(w)}" for r, w in enumerate(p))
        ]
    else:
        changes = [0] + [t for t in range(1, len(p)) if not np.allclose(p[t], p[t - 1])]
        spans = [(s, (changes + [len(p)])[i + 1] - 1) for i, s in enumerate(changes)]
        lines = [
            f"{alignment.rule}: schedule "
            + ", ".join(f"steps {a}-{b}: {format_preference(p[a])}" for a, b in spans)
        ]
    for r in alignment.experts:
        lines.append(
            f"  {r['name']:<12} {format_preference(r['preference']):<18} {r['scope']:<12} "
            f"return {r['return_mean']:.2f} ± {r['return_std']:.2f} "
            f"(solo {r['solo_mean']:.2f}, {r['ratio']:.0%})"
        )
    return lines
