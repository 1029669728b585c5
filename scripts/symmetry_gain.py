"""What averaging a trained network over the grid's symmetries gains, over several runs.

    python scripts/symmetry_gain.py EVAL.json [EVAL.json ...] [--base none]

Each file is the output of ``gpbppo evaluate RUN --json [--symmetry G]`` for one run and one
``G`` (the file records both); every run must be evaluated under the same preferences, episodes
and seed for each ``G`` (so each run's figures under two ``G`` are paired: the same parameters
on the same layouts). Prints, per ``G``, the paired % of the optimum at each preference, its
mean over the preferences and the worst preference, each as the mean over runs ± the
half-width of its 95% t interval (over two runs or more); then each ``G`` against ``--base``: the mean of the runs'
differences, its 95% t interval and p-value (a paired t-test over runs, Holm-adjusted over the
measures and ``G``, ``evaluation.stats.paired_comparisons``).

Why a script, not a command: a diagnostic of the gathering grids used to choose what the
preset does (docs/results/ablation/symmetry.md), as ``scripts/step_regret.py`` is.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

from gpbppo.evaluation.stats import holm, paired_comparisons
from gpbppo.networks.symmetry import SYMMETRIES
from gpbppo.preferences import format_preference


def load(files) -> tuple[list[str], dict[str, dict[str, np.ndarray]]]:
    """``(preference labels, {symmetry: {run: fractions (P,)}})`` from ``gpbppo evaluate
    --json`` files; ``ValueError`` where two files disagree on the preferences or one run and
    symmetry appear twice."""
    labels = None
    table: dict[str, dict[str, np.ndarray]] = defaultdict(dict)
    for file in files:
        data = json.loads(Path(file).read_text())
        rows = data["results"]
        these = [format_preference(row["preference"]) for row in rows]
        if labels is None:
            labels = these
        elif these != labels:
            raise ValueError(f"{file}: preferences {these}, the first file's {labels}")
        symmetry, run = data.get("symmetry", "none"), str(data["run"])
        if run in table[symmetry]:
            raise ValueError(f"{file}: run {run} under symmetry {symmetry} given twice")
        table[symmetry][run] = np.array([100 * row["fraction_of_optimum"] for row in rows])
    if labels is None:
        raise ValueError("give at least one file")
    return labels, dict(table)


def measures(fractions: np.ndarray, labels: list[str]) -> dict[str, np.ndarray]:
    """``{measure: per-run values}`` of ``fractions (R, P)``: each preference, the mean over
    them and the worst."""
    out = {label: fractions[:, i] for i, label in enumerate(labels)}
    out["mean"] = fractions.mean(1)
    out["worst"] = fractions.min(1)
    return out


def half_width(values: np.ndarray) -> float:
    """Half-width of the 95% t interval of the mean of ``values`` (0 for one value)."""
    n = len(values)
    if n < 2:
        return 0.0
    return float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / np.sqrt(n))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", help="gpbppo evaluate --json outputs")
    parser.add_argument("--base", default="none", help="the symmetry the others are set against")
    args = parser.parse_args(argv)
    labels, table = load(args.files)
    if args.base not in table:
        raise SystemExit(f"no file evaluated under --base {args.base}")
    runs = sorted(table[args.base])
    names = list(labels) + ["mean", "worst"]
    print("| symmetry | runs | " + " | ".join(names) + " |")
    print("|" + "---|" * (len(names) + 2))
    by_symmetry = {}
    order = [args.base] + sorted(set(table) - {args.base}, key=SYMMETRIES.index)
    for symmetry in order:
        per_run = table[symmetry]
        if sorted(per_run) != runs:
            raise SystemExit(f"symmetry {symmetry} has runs {sorted(per_run)}, the base {runs}")
        values = measures(np.stack([per_run[r] for r in runs]), labels)
        by_symmetry[symmetry] = values
        cells = [
            f"{values[m].mean():.1f}" + (f" ± {half_width(values[m]):.1f}" if len(runs) > 1 else "")
            for m in names
        ]
        print(f"| {symmetry} | {len(runs)} | " + " | ".join(cells) + " |")
    if len(runs) < 2:
        print("\n(one run: no interval over runs)")
        return
    print()
    print("| symmetry | against | measure | difference | 95% interval | p (Holm) |")
    print("|---|---|---|---|---|---|")
    rows = []
    for symmetry in order[1:]:
        values = by_symmetry[symmetry]
        for m in names:
            pair = {symmetry: values[m], args.base: by_symmetry[args.base][m]}
            rows.append((symmetry, m, paired_comparisons(pair)[0]))
    for (symmetry, m, row), p in zip(rows, holm([r["p_value"] for *_, r in rows]), strict=True):
        print(
            f"| {symmetry} | {args.base} | {m} | {row['mean_difference']:+.2f} | "
            f"[{row['ci_low']:+.2f}, {row['ci_high']:+.2f}] | {p:.3g} |"
        )


if __name__ == "__main__":
    main()
