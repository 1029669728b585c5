"""Named starting points for a ``PPOConfig`` (``gpbppo train --preset NAME``).

A preset is a set of field values over ``PPOConfig``'s defaults; the fields a command or caller
sets explicitly win over it. The config records the preset it started from
(``PPOConfig.preset``), so ``run.json`` and every checkpoint header name it.

``thesis``: exactly Table A.1 and the thesis' architecture, i.e. ``PPOConfig``'s own defaults
(docs/spec.md §3); the default of ``gpbppo reproduce`` so that the reproduction stays faithful.

``aligned``: the project's own, the default of ``gpbppo train`` and ``quickstart`` on the
gathering grids (``default_preset``): the thesis' settings with the options that the ablation of
docs/results/ablation measured to make the policy follow the preference better (docs/spec.md
§3.6). It follows that study: an arm that measures better moves into it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

THESIS = "thesis"
ALIGNED = "aligned"


@dataclass(frozen=True)
class Preset:
    """A named set of config values.

    Attributes:
        name: what ``--preset`` takes and ``PPOConfig.preset`` records.
        values: ``{field: value}`` over ``PPOConfig``'s defaults (empty: the defaults).
        description: one line for ``--help`` and the docs: what differs from the thesis, why.
    """

    name: str
    values: dict[str, Any] = field(default_factory=dict)
    description: str = ""


PRESETS: dict[str, Preset] = {
    THESIS: Preset(THESIS, {}, "Table A.1 and the thesis' architecture, unchanged"),
    ALIGNED: Preset(
        ALIGNED,
        # docs/results/ablation (gather-2obj, 1e6 steps, 3 seeds each, 95% t intervals over
        # seeds, Holm over the study's comparisons): with time observed and lr 1e-3,
        # the item-value plane reached 90.2 +- 0.4% of the paired optimum against the thesis'
        # planes' 86.5 +- 6.6%; the grid seen from the agent on top of it 95.7 +- 0.7% (worst
        # preference 94.8 +- 0.5% against 89.0 +- 0.2%); masking the actions that leave the
        # agent in place on top of that 96.3 +- 0.1% (worst preference 95.6 +- 0.3%, +0.8
        # points, p 0.07); gamma 0.98 on top of that lifts the corners but not the worst
        # preference (-0.4); the item planes scaled by w on top of that (preference_input
        # scaled: an objective of weight 0 not seen) 97.1 +- 0.2% (+0.8 points, p 0.001; the
        # corners 98.5-98.6% against 96.9-97.0%, 3.0 worthless items there against 4.2-4.3)
        # at the same worst preference (95.5 +- 0.1%, -0.1 [-0.3, +0.1]), so it moved in;
        # training on every transition mapped by a random symmetry of the grid on top of that
        # (sample_symmetry dihedral, 0.96x the training speed) lifts the worst preference to
        # 95.9 +- 0.3% (+0.5 [+0.2, +0.7], p 0.06, above the scaled arm on every seed) at the
        # same mean (-0.1 [-1.0, +0.8]), so it moved in as "auto" (the largest group a layout's
        # walls keep: dihedral on the open squares, none where no mirroring keeps them); one
        # logit per direction, shared by its move and its collect, on top of that
        # (direction_logits: with a logit each, the mask showed the policy the items of weight
        # 0 that the scaled planes hide, and it turned into them, hidden-items.md) lifts the
        # corners from 97.9 +- 1.7% to 99.4 +- 0.1% and halves the items worth nothing there
        # (1.58 +- 0.11 against 3.53 +- 0.59, Welch p 0.004) at the same worst preference
        # (96.0 +- 0.2%, +0.0 [-0.2, +0.3]) and mean +0.8 [-0.2, +1.7], so it moved in. The
        # time-to-go plane removes the greedy policy's endless loops (without time a
        # deterministic no-op is absorbing) and lifts the return at 1e6 steps; lr 1e-3 is the
        # rate every arm of that study trained with; the entropy bonus stays the thesis' 0.01
        # (trained without it, one seed, the policy was neither sharper nor better:
        # docs/results/ablation/greedy.md). The egocentric view makes training 3.2x
        # slower on gather-2obj and 5.7x on gather-3obj (a (2H - 1, 2W - 1) grid through the
        # trunk, benchmarks/preset_throughput.py); folding it 2 x 2 into channels
        # (space_to_depth) wins back 2.1-2.7x but costs about a point of the optimum at 1e6
        # steps, so it is not taken; the mask costs nothing measurable, and the scaling is one
        # multiply per input cell (not benchmarked on its own)
        {
            "observe_time": True,
            "preference_input": "scaled",
            "egocentric": True,
            "mask_no_ops": True,
            "learning_rate": 1e-3,
            "sample_symmetry": "auto",
            "direction_logits": True,
        },
        "the project's, for the gathering grids: the thesis' with the time-to-go plane and "
        "the horizon terminal (observe_time), a plane of each cell's item value w . items and "
        "each objective's item plane scaled by its weight (preference_input scaled), the grid "
        "seen from the agent (egocentric), the actions that leave the agent in place masked "
        "(mask_no_ops) with one logit per direction for its move and its collect "
        "(direction_logits), each transition also learned mapped by a random symmetry of the "
        "grid the layout keeps (sample_symmetry auto) and lr 1e-3, the best measured arms of "
        "docs/results/ablation",
    ),
    "mujoco": Preset(
        "mujoco",
        {
            "env_id": "mo-halfcheetah-v5",
            "total_steps": 1_000_000,
            "num_envs": 8,
            "num_steps": 256,
            "num_epochs": 10,
            "num_minibatches": 32,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_eps": 0.2,
            "ent_coef": 0.0,
            "vf_coef": 0.5,
            "max_grad_norm": 0.5,
            "resample_every": 1,
            "normalize_observations": True,
            "normalize_rewards": True,
            "mlp_features": (64, 64),
            "head_features": 64,
        },
        "MuJoCo (continuous actions): CleanRL's ppo_continuous_action (1e6 steps, batch 2048, "
        "10 epochs of 32 minibatches, lr 3e-4 annealed, gamma 0.99, lambda 0.95, clip 0.2, no "
        "entropy bonus, state-independent log-std from 0, observations and rewards normalised, "
        "64-wide layers); ours: 8 envs x 256 steps for its 1 x 2048, our ReLU trunk and heads "
        "for its separate tanh MLPs, no value clipping, a fresh preference every episode",
    ),
}


def default_preset(gathering: bool) -> str:
    """The preset ``gpbppo train`` and ``quickstart`` start from when none is named: the
    project's on a gathering grid (``gathering``), where its values were measured and where its
    options exist; the thesis' on every other environment."""
    return ALIGNED if gathering else THESIS


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ``ValueError`` listing the known ones otherwise."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(preset_names())})") from None


__all__ = ["ALIGNED", "PRESETS", "THESIS", "Preset", "default_preset", "get_preset", "preset_names"]
