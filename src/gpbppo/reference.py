"""Reference figures as data: the thesis' results and the exact ceilings (docs/spec.md §5)."""

from __future__ import annotations

# mean return at the selected preferences, thesis Table 5.3 (K=2): (standard PPO, GPB PPO)
THESIS_TABLE_5_3: dict[tuple[float, ...], tuple[float, float]] = {
    (1.0, 0.0): (5.99, 5.98),
    (0.9, 0.1): (5.63, 5.53),
    (0.7, 0.3): (5.59, 5.56),
    (0.53, 0.47): (5.49, 5.54),
    (0.5, 0.5): (5.40, 5.55),
    (0.45, 0.55): (5.51, 5.56),
    (0.33, 0.67): (5.59, 5.57),
    (0.2, 0.8): (5.57, 5.56),
    (0.15, 0.85): (5.60, 5.59),
    (0.0, 1.0): (6.00, 5.97),
}

# the same for K=3, thesis Table 5.10 (its labels [0,0,0.25,0.75] and [0,1,0.2,0.7] are the
# selected [0,0.25,0.75] and [0.1,0.2,0.7], docs/spec.md §6)
THESIS_TABLE_5_10: dict[tuple[float, ...], tuple[float, float]] = {
    (1.0, 0.0, 0.0): (5.99, 5.95),
    (0.0, 0.25, 0.75): (5.85, 5.77),
    (0.1, 0.2, 0.7): (5.45, 5.67),
    (0.66, 0.32, 0.02): (5.77, 5.68),
    (0.04, 0.92, 0.04): (5.55, 5.77),
    (0.5, 0.0, 0.5): (5.85, 5.75),
    (0.25, 0.5, 0.25): (5.57, 5.55),
    (0.33, 0.33, 0.34): (5.48, 5.52),
}
THESIS_COMPARE = {"gather-2obj": THESIS_TABLE_5_3, "gather-3obj": THESIS_TABLE_5_10}

# upper bounds on the mean return (dynamic programme over collection orders, docs/spec.md §5)
CEILINGS: dict[str, dict[tuple[float, ...], float]] = {
    "gather-2obj": {
        (1.0, 0.0): 5.99,
        (0.9, 0.1): 5.89,
        (0.7, 0.3): 5.71,
        (0.53, 0.47): 5.61,
        (0.5, 0.5): 5.59,
        (0.45, 0.55): 5.62,
        (0.33, 0.67): 5.69,
        (0.2, 0.8): 5.80,
        (0.15, 0.85): 5.85,
        (0.0, 1.0): 6.00,
    },
    "gather-3obj": {
        (1.0, 0.0, 0.0): 6.00,
        (0.0, 0.25, 0.75): 6.00,
        (0.1, 0.2, 0.7): 5.91,
        (0.66, 0.32, 0.02): 5.98,
        (0.04, 0.92, 0.04): 5.97,
        (0.5, 0.0, 0.5): 5.98,
        (0.25, 0.5, 0.25): 5.79,
        (0.33, 0.33, 0.34): 5.75,
    },
}


def _key(preference) -> tuple[float, ...]:
    return tuple(round(float(v), 4) for v in preference)


def ceiling(env_id: str, preference) -> float | None:
    """The docs/spec.md §5 upper bound for ``preference`` on ``env_id``, if one is tabulated."""
    name = env_id.removesuffix("-v0")
    table = {_key(k): v for k, v in CEILINGS.get(name, {}).items()}
    return table.get(_key(preference))


def thesis_gpb(env_id: str, preference) -> tuple[float, float] | None:
    """Thesis (standard PPO, GPB PPO) mean returns for ``preference`` (Tables 5.3 and 5.10),
    if the thesis reports it for ``env_id``."""
    table = THESIS_COMPARE.get(env_id.removesuffix("-v0"), {})
    return {_key(k): v for k, v in table.items()}.get(_key(preference))


# grid-wide mean return by training granularity (Tables 5.4 and 5.11)
THESIS_GRANULARITY: dict[str, dict[str, float]] = {
    "gather-2obj": {"float": 5.60, "0.05": 5.58, "0.1": 5.61},
    "gather-3obj": {"float": 5.63, "0.05": 5.58, "0.1": 5.57},
}

# distinct preferences used in the region shift with M=5 (K=2), by look-ahead L
THESIS_DISTINCT_PREFERENCES: dict[int, int] = {1: 2, 5: 26, 10: 51, 15: 76}
