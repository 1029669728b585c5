"""``gpbppo sweep-report``: one table, with confidence intervals, of the arms of one or more sweeps.

An *arm* is one point of a sweep (``sweep.csv``'s ``point``), trained at several seeds. For each
arm the report gives, over its seeds, the mean and the 95% confidence interval of the paired
fraction of the optimum (on average over the preferences, at the worst preference and at each
one), the mean items of each objective collected, and the items of objectives that a preference
gives no weight (worth nothing there: the measure of whether the policy follows ``w``).

Seeds are the unit: a run's figures are means over its own episodes, and the interval is
Student's t over the runs (``n - 1`` degrees of freedom), so it counts the spread between
training seeds, which dominates the episodes' standard error. Each arm is compared with a
baseline arm by Welch's t-test on the seeds' mean and worst-preference fractions, with Holm's
correction over the arms (``evaluation.stats.holm``).

It reads only ``sweep.json`` / ``sweep.csv``; it writes ``report.md``, ``arms.csv`` and
``figures/``. The exact ``gpbppo sweep`` command of each sweep is written under the table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats

from gpbppo.evaluation.stats import holm
from gpbppo.files import atomic_write_text
from gpbppo.results_io import read_csv, read_json, write_csv

CONFIDENCE = 0.95


def _interval(values) -> tuple[float, float | None]:
    """Mean and the half-width of its t confidence interval (None for one value)."""
    values = np.asarray(values, float)
    mean = float(values.mean())
    if values.size < 2:
        return mean, None
    se = values.std(ddof=1) / np.sqrt(values.size)
    return mean, float(stats.t.ppf(0.5 + CONFIDENCE / 2, values.size - 1) * se)


def _items(text) -> list[float]:
    """``"4.70/0.72"`` (``sweep.csv``'s ``items@[w]``) -> ``[4.7, 0.72]``."""
    return [float(v) for v in str(text).split("/")]


def _preference(label: str) -> list[float]:
    """``"[0.9,0.1]"`` -> ``[0.9, 0.1]``."""
    return [float(v) for v in label.strip("[]").split(",")]


def load_arms(sweep_dirs: list[Path]) -> tuple[list[dict], list[dict]]:
    """``(arms, sweeps)``: each arm's seeds' rows, and each sweep's ``sweep.json``.

    An arm is named by its point; with several sweeps, by ``<sweep folder>/<point>``. Arms with
    no paired-optimum columns (runs off the gathering grids) raise ``ValueError``.
    """
    arms: dict[str, dict] = {}
    sweeps = []
    for folder in map(Path, sweep_dirs):
        summary_path, rows_path = folder / "sweep.json", folder / "sweep.csv"
        if not summary_path.is_file() or not rows_path.is_file():
            raise ValueError(f"{folder} is not a finished sweep (no sweep.json and sweep.csv)")
        summary = read_json(summary_path)
        sweeps.append({"folder": folder, **summary})
        for row in read_csv(rows_path):
            if row.get("mean_fraction") in (None, ""):
                raise ValueError(f"{rows_path}: no paired optimum (a gathering grid's sweep?)")
            name = row["point"] if len(sweep_dirs) == 1 else f"{folder.name}/{row['point']}"
            arms.setdefault(name, {"arm": name, "rows": []})
            arms[name]["rows"].append(row)
    return list(arms.values()), sweeps


def summarize(arm: dict) -> dict:
    """One arm's figures over its seeds.

    Returns ``arm``, ``seeds``, ``mean_fraction`` / ``min_fraction`` and, per preference label
    ``w``, ``fraction@w`` (each with ``_ci``, the 95% half-width), ``items@w`` (mean items of
    each objective) and, where ``w`` has zero weights, ``off_items@w`` (with ``_ci``): the
    items of those objectives, per episode.
    """
    rows = arm["rows"]
    out = {"arm": arm["arm"], "seeds": len(rows)}
    labels = [c.removeprefix("fraction@") for c in rows[0] if c.startswith("fraction@")]
    for column in ["mean_fraction", "min_fraction", *(f"fraction@{w}" for w in labels)]:
        out[column], out[f"{column}_ci"] = _interval([r[column] for r in rows])
    for w in labels:
        items = np.array([_items(r[f"items@{w}"]) for r in rows])  # (seeds, K)
        out[f"items@{w}"] = items.mean(0).tolist()
        zero = np.asarray(_preference(w)) == 0
        if zero.any():
            out[f"off_items@{w}"], out[f"off_items@{w}_ci"] = _interval(items[:, zero].sum(1))
    out["labels"] = labels
    return out


def compare(arms: list[dict], baseline: str, versus: dict[str, str] | None = None) -> list[dict]:
    """Every other arm minus its baseline: Welch's t-test on the seeds' ``mean_fraction`` and
    ``min_fraction``, the difference with its 95% interval, raw and Holm-adjusted p-values
    (adjusted over the comparisons, for each column). An arm's baseline is ``baseline``, or
    ``versus[arm]`` where given: an arm that changes one thing of another arm is compared with
    that one (each row names its ``baseline``)."""
    by_name = {a["arm"]: a for a in arms}
    versus = dict(versus or {})
    for name in (baseline, *versus, *versus.values()):
        if name not in by_name:
            raise ValueError(f"baseline {name!r} is not an arm ({', '.join(by_name)})")
    rows = []
    for column in ("mean_fraction", "min_fraction"):
        group = []
        for arm in arms:
            against = versus.get(arm["arm"], baseline)
            if arm["arm"] == against:
                continue
            a = np.array([r[column] for r in arm["rows"]], float)
            b = np.array([r[column] for r in by_name[against]["rows"]], float)
            row = {
                "arm": arm["arm"],
                "baseline": against,
                "column": column,
                "difference": float(a.mean() - b.mean()),
            }
            if a.size > 1 and b.size > 1 and (a.std() > 0 or b.std() > 0):
                test = stats.ttest_ind(a, b, equal_var=False)
                low, high = test.confidence_interval(CONFIDENCE)
                row.update(ci_low=float(low), ci_high=float(high), p_value=float(test.pvalue))
            else:
                row.update(ci_low=None, ci_high=None, p_value=None)
            group.append(row)
        tested = [r for r in group if r["p_value"] is not None]
        for row, adjusted in zip(tested, holm([r["p_value"] for r in tested]), strict=True):
            row["p_holm"] = float(adjusted)
        rows += group
    return rows


def _cli_value(value) -> str:
    """A config value as ``gpbppo sweep --set/--grid`` reads it back (``cli.fields``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_cli_value(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _steps(steps) -> str:
    """``1000000`` -> ``"1e6"``, ``2500000`` -> ``"2.5e6"``, ``512`` -> ``"512"``."""
    steps = int(steps)
    if steps < 10_000:
        return str(steps)
    mantissa, exponent = f"{steps:e}".split("e")
    return f"{float(mantissa):g}e{int(exponent)}"


def sweep_command(summary: dict) -> str:
    """The ``gpbppo sweep`` command that made a sweep, from its ``sweep.json``."""
    parts = ["gpbppo sweep", f"--env {summary['env_id']}", f"--steps {_steps(summary['steps'])}"]
    if summary.get("preset", "thesis") != "thesis":
        parts.append(f"--preset {summary['preset']}")
    parts += [f"--set {k}={_cli_value(v)}" for k, v in summary.get("base", {}).items()]
    parts += [
        f"--grid {k}=" + ",".join(_cli_value(v) for v in values)
        for k, values in summary.get("grid", {}).items()
    ]
    parts.append("--seeds " + " ".join(str(s) for s in summary["seeds"]))
    parts.append(f"--episodes {summary['episodes']}")
    for w in summary.get("preferences") or []:
        parts.append("--preference " + ",".join(f"{v:g}" for v in w))
    parts.append(f"--out {summary['folder']}")
    return " ".join(parts)


def _pct(mean, half) -> str:
    return (
        "–"
        if mean is None
        else f"{100 * mean:.1f}" + ("" if half is None else f" ± {100 * half:.1f}")
    )


def _num(mean, half) -> str:
    return f"{mean:.2f}" + ("" if half is None else f" ± {half:.2f}")


def _table(summaries: list[dict]) -> list[str]:
    labels = summaries[0]["labels"]
    off = [w for w in labels if f"off_items@{w}" in summaries[0]]
    head = ["arm", "seeds", "mean %", "worst %", *(f"{w} %" for w in labels)]
    head += [f"0-weight items {w}" for w in off]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summaries:
        cells = [f"`{s['arm']}`", str(s["seeds"])]
        cells += [_pct(s[c], s[f"{c}_ci"]) for c in ("mean_fraction", "min_fraction")]
        cells += [_pct(s[f"fraction@{w}"], s[f"fraction@{w}_ci"]) for w in labels]
        cells += [_num(s[f"off_items@{w}"], s[f"off_items@{w}_ci"]) for w in off]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_sweep_report(
    sweep_dirs: list[Path],
    out: Path,
    title: str = "Ablation",
    baseline: str | None = None,
    notes: list[str] | None = None,
    command: str | None = None,
    versus: dict[str, str] | None = None,
) -> Path:
    """Write ``out/report.md``, ``out/arms.csv`` and ``out/figures/fraction_by_preference.png``
    from finished sweeps; returns the report's path. ``baseline``: the arm the others are
    compared with (default: the first arm); ``versus``: ``{arm: its baseline}`` for arms
    compared with another (``compare``). ``command``: the command that made this report,
    listed after the sweeps' own so that a reader can remake it from their files."""
    from gpbppo import plots

    arms, sweeps = load_arms(sweep_dirs)
    summaries = [summarize(a) for a in arms]
    if len({tuple(s["labels"]) for s in summaries}) != 1:
        raise ValueError("the sweeps were evaluated at different preferences")
    baseline = baseline or summaries[0]["arm"]
    comparisons = compare(arms, baseline, versus)
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    arms_csv = write_csv(
        out / "arms.csv",
        [
            {k: (v if v is not None else "") for k, v in s.items() if k != "labels"}
            for s in summaries
        ],
    )
    figure = plots.plot_arms(arms_csv, out / "figures" / "fraction_by_preference.png")

    lines = [f"# {title}", ""]
    for note in notes or ():  # each its own paragraph (consecutive lines would run together)
        lines += [note, ""]
    lines += [
        "Paired fraction of the exact optimum of the episodes played (%), mean over seeds ± the "
        f"half-width of its {CONFIDENCE:.0%} t interval over seeds; *0-weight items*: items "
        "collected per episode of the objectives that preference gives no weight (worth "
        "nothing there).",
        "",
        *_table(summaries),
        "",
        f"![fraction of the optimum by preference]({figure.relative_to(out).as_posix()})",
        "",
        f"## Against `{baseline}`" if not versus else "## Each arm against its baseline",
        "",
        f"Welch's t-test over seeds; difference in points of the optimum, {CONFIDENCE:.0%} "
        "interval, p-value adjusted by Holm over the comparisons.",
        "",
        "| arm | against | measure | difference | interval | p (Holm) |",
        "|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        interval = (
            "–" if c["ci_low"] is None else f"[{100 * c['ci_low']:+.1f}, {100 * c['ci_high']:+.1f}]"
        )
        p = "–" if c.get("p_holm") is None else f"{c['p_holm']:.3g}"
        measure = "mean" if c["column"] == "mean_fraction" else "worst preference"
        lines.append(
            f"| `{c['arm']}` | `{c['baseline']}` | {measure} | {100 * c['difference']:+.1f} | "
            f"{interval} | {p} |"
        )
    lines += ["", "## Commands", ""]
    for summary in sweeps:
        lines += ["```", sweep_command(summary), "```", ""]
        lines.append(
            f"({summary['backend']} backend, gpbppo {summary.get('gpbppo_version', '?')}; "
            f"{len(summary.get('failed', {}))} failed task(s))"
        )
        lines.append("")
    if command:
        lines += ["This report:", "", "```", command, "```", ""]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


__all__ = ["compare", "load_arms", "summarize", "sweep_command", "write_sweep_report"]
