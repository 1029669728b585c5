"""``report.md`` and figures from the results files of a reproduction, beside the thesis."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from gpbppo import plots
from gpbppo._version import __version__
from gpbppo.files import atomic_write_text
from gpbppo.preferences import format_preference
from gpbppo.reference import (
    THESIS_DISTINCT_PREFERENCES,
    THESIS_GRANULARITY,
    thesis_gpb,
)
from gpbppo.results_io import read_csv, read_json, vector


def _num(v, digits=2) -> str:
    return "–" if v is None or v == "" else f"{float(v):.{digits}f}"


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()}, Python {platform.python_version()}"


def _fraction(row: dict | None, name: str) -> str:
    """``row[name]`` as a percentage, ± ``row[name + "_se"]`` where the file has it."""
    if not row or row.get(name) in (None, ""):
        return "–"
    se = row.get(f"{name}_se")
    spread = "" if se in (None, "") else f" ± {100 * float(se):.1f}"
    return f"{100 * float(row[name]):.1f}{spread}%"


def _spread(row: dict | None) -> str:
    return f"{_num(row['return_mean'])} ± {_num(row['return_std'])}" if row else "–"


def compare_table(results: Path, env_id: str) -> list[str]:
    """The compare protocol's table. With the optimum columns (``compare.csv`` since the
    optimum was wired in), each method's mean return is set beside the optimum of its own
    episodes, as a paired fraction ± its standard error; older files give the §5.2 ceiling."""
    rows = read_csv(results / "compare.csv")
    by_pref: dict[tuple, dict] = {}
    for row in rows:
        by_pref.setdefault(tuple(vector(row, "preference")), {})[row["method"]] = row
    paired = any(row.get("optimum_mean") not in (None, "") for row in rows)
    # files since the items up to the last item of value were recorded (evaluation.paired)
    on_the_way = any(vector(row, "items_to_last_gain_mean") for row in rows)
    if paired:
        lines = [
            "| preference | thesis PPO | thesis GPB | our PPO | PPO / optimum | our GPB | "
            "optimum | GPB / optimum | GPB items per objective |"
            + (
                " of them up to its last item of value | optimal plans' items |"
                if on_the_way
                else ""
            ),
            "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if on_the_way else ""),
        ]
    else:
        lines = [
            "| preference | ceiling | thesis PPO | thesis GPB | our PPO | our GPB | GPB / ceiling |",
            "|---|---|---|---|---|---|---|",
        ]
    for pref, methods in by_pref.items():
        gpb, ppo = methods.get("gpb"), methods.get("ppo")
        thesis = thesis_gpb(env_id, pref)
        thesis_cells = (
            f"{_num(thesis[0]) if thesis else '–'} | {_num(thesis[1]) if thesis else '–'}"
        )
        if paired:
            cells = [_items(gpb, "items_mean")]
            if on_the_way:
                cells += [_items(gpb, "items_to_last_gain_mean"), _items(gpb, "optimum_items_mean")]
            lines.append(
                f"| {format_preference(pref)} | {thesis_cells} | {_spread(ppo)} | "
                f"{_fraction(ppo, 'fraction_of_optimum')} | {_spread(gpb)} | "
                f"{_num(gpb.get('optimum_mean'))} | {_fraction(gpb, 'fraction_of_optimum')} | "
                + " | ".join(cells)
                + " |"
            )
        else:
            lines.append(
                f"| {format_preference(pref)} | {_num(gpb.get('ceiling'))} | {thesis_cells} | "
                f"{_spread(ppo)} | {_spread(gpb)} | {_fraction(gpb, 'fraction_of_ceiling')} |"
            )
    if paired:
        lines += [
            "",
            "Optimum: the mean exact optimum of the episodes GPB PPO played (docs/spec.md "
            "§5.3). Each method's fraction is its mean return over the mean optimum of its own "
            "episodes (standard PPO plays other layouts, §4.2), ± the delta-method standard "
            "error; the §5.2 ceilings were measured on other layouts and are not used.",
        ]
    if on_the_way:
        lines += [
            "",
            "Items up to its last item of value: those GPB PPO collected until the last step "
            "whose reward was worth something at the preference, the count to set beside the "
            "optimal plans' (which end there); at a weight of 0 they are the worthless items "
            "collected on the way, not those walked into once nothing of value was left.",
        ]
    return lines


def _items(row: dict | None, prefix: str) -> str:
    """``row``'s vector ``prefix`` as ``a / b / ...`` (two decimals); "–" where absent."""
    values = vector(row, prefix) if row else []
    return " / ".join(f"{v:.2f}" for v in values) if values else "–"


def _front_section(results: Path, figures: Path, rel) -> list[str]:
    front = read_json(results / "front.json")
    lines = [
        "## Generalisation: the front over the 0.01 grid",
        "",
        f"{front['num_preferences']} preferences x {front['episodes']} episodes. Hypervolume "
        f"{front['hypervolume']:.3f} (reference point {front['reference_point']}), expected "
        f"utility {front['expected_utility']:.3f}, sparsity {front['sparsity']:.4f}, "
        f"cardinality {front['cardinality']}, mean return {front['mean_return']:.3f}.",
        "",
    ]
    lines += [f"![{p.stem}]({rel(p)})" for p in plots.plot_front(results / "front.csv", figures)]
    return lines


def _compare_section(results: Path, figures: Path, rel, env_id: str) -> list[str]:
    path = plots.plot_compare(results / "compare.csv", figures)
    settings = read_json(results / "compare.json")
    if settings.get("rollout_improvement", False):
        actions = [
            "Actions: each method's greedy policy improved by one step of rollout (every action "
            "tried, then the greedy policy simulated to the horizon; docs/spec.md §5.5).",
            "",
        ]
    elif settings.get("greedy", False):
        actions = ["Actions: the most likely one (greedy), for every method.", ""]
    else:
        actions = []
    return [
        "## GPB PPO vs standard PPO at the selected preferences (thesis Table 5.3 / 5.10)",
        "",
        *actions,
        *compare_table(results, env_id),
        "",
        f"![compare]({rel(path)})",
    ]


def _granularity_section(results: Path, figures: Path, rel, env_id: str) -> list[str]:
    gran = read_json(results / "granularity.json")
    path = plots.plot_granularity(results / "granularity.csv", figures)
    lines = [
        "## Sampling granularity (thesis Tables 5.4/5.5, 5.11/5.12)",
        "",
        "Per-preference mean return over the grid. Comparisons: paired t-test over preferences, "
        "95% CI from the t distribution, p-values Holm-corrected.",
        "",
        "| model | N | mean | std | min | max | thesis mean |",
        "|---|---|---|---|---|---|---|",
    ]
    thesis = THESIS_GRANULARITY.get(env_id, {})
    for name, d in gran["descriptives"].items():
        lines.append(
            f"| {name} | {d['N']} | {d['mean']:.3f} | {d['std']:.3f} | {d['min']:.3f} | "
            f"{d['max']:.3f} | {_num(thesis.get(name))} |"
        )
    lines += [
        "",
        "| A | B | mean diff | std error | 95% CI | p | p (Holm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in gran["comparisons"]:
        lines.append(
            f"| {c['A']} | {c['B']} | {c['mean_difference']:.4f} | {c['std_error']:.4f} | "
            f"[{c['ci_low']:.4f}, {c['ci_high']:.4f}] | {c['p_value']:.3g} | {c['p_holm']:.3g} |"
        )
    return [*lines, "", f"![granularity]({rel(path)})"]


def _time_shift_section(results: Path, figures: Path, rel) -> list[str]:
    rows = read_csv(results / "time_shift.csv")
    lines = [
        "## Time-dependent preference shift (Figures 5.10/5.11, 5.16/5.17)",
        "",
        "Final cumulative return (mean over episodes) per period and sequence.",
        "",
        "| period P | sequence | GPB PPO | standard PPO |",
        "|---|---|---|---|",
    ]
    last = max(r["step"] for r in rows)
    finals: dict[tuple, dict] = {}
    for r in rows:
        if r["step"] == last:
            key = (int(r["period"]), int(r["sequence"]))
            finals.setdefault(key, {})[r["method"]] = r["cumulative_return"]
    for (period, seq), m in sorted(finals.items(), key=lambda item: (-item[0][0], item[0][1])):
        lines.append(f"| {period} | {seq} | {_num(m.get('gpb'))} | {_num(m.get('ppo'))} |")
    lines.append("")
    lines += [
        f"![{p.stem}]({rel(p)})" for p in plots.plot_time_shift(results / "time_shift.csv", figures)
    ]
    return lines


def _region_shift_section(results: Path) -> list[str]:
    rows = read_csv(results / "region_shift.csv")
    regions = sorted(
        {k.split("_")[0] for k in rows[0] if k.startswith("region") and k.endswith("_0")}
    )
    k = len(vector(rows[0], "objective"))
    header = " | ".join(f"{r} rewards | {r} ratio" for r in regions)
    lines = [
        "## Region-dependent shift with look-ahead (Tables 5.6-5.9, 5.13-5.16)",
        "",
        "M = 5 rollouts; the return weights each item by the preference of the region where "
        "it was collected; ratio = collected / initially present in the region.",
        "",
        f"| L | objective rewards | return | {header} | transitions | distinct prefs | "
        "thesis distinct |",
        "|---" * (6 + 2 * len(regions)) + "|",
    ]
    for r in rows:
        cells = [
            f"{int(r['L'])}",
            format_preference([round(v, 2) for v in vector(r, "objective")]),
            f"{r['return_mean']:.2f} ± {r['return_std']:.2f}",
        ]
        for reg in regions:
            cells.append(format_preference([round(v, 2) for v in vector(r, f"{reg}_objective")]))
            cells.append(format_preference([round(v, 2) for v in vector(r, f"{reg}_ratio")]))
        thesis_d = THESIS_DISTINCT_PREFERENCES.get(int(r["L"])) if k == 2 else None
        cells += [
            f"{r['transitions']:.1f}",
            f"{int(r['distinct_preferences'])}",
            str(thesis_d) if thesis_d else "–",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def inference_table(results: Path) -> list[str]:
    """Mean error per source and number of demonstration episodes, and per preference."""
    rows = read_csv(results / "inference.csv")
    counts = sorted({int(r["demos"]) for r in rows})
    lines = [
        "| demonstrator | preference | " + " | ".join(f"{n} ep." for n in counts) + " |",
        "|---|---|" + "---|" * len(counts),
    ]
    groups: dict[tuple, dict] = {}
    for r in rows:
        groups.setdefault((r["source"], tuple(vector(r, "preference"))), {})[int(r["demos"])] = r
    names = {"gpb": "GPB PPO (itself)", "ppo": "standard PPO"}
    for source in sorted({s for s, _ in groups}):
        keys = [key for key in groups if key[0] == source]
        for key in keys:
            cells = [
                f"{groups[key][n]['error_mean']:.3f} ± {groups[key][n]['error_se']:.3f}"
                for n in counts
            ]
            name, pref = names.get(source, source), format_preference(key[1])
            lines.append(f"| {name} | {pref} | " + " | ".join(cells) + " |")
        means = [sum(groups[key][n]["error_mean"] for key in keys) / len(keys) for n in counts]
        lines.append(
            f"| **{names.get(source, source)}** | **mean** | "
            + " | ".join(f"**{m:.3f}**" for m in means)
            + " |"
        )
    lines += [
        "",
        "Utility ratio: the expert's own scalarised return when GPB PPO follows the inferred "
        "preference, over its return when it follows the true one (mean over preferences).",
        "",
        "| demonstrator | " + " | ".join(f"{n} ep." for n in counts) + " |",
        "|---|" + "---|" * len(counts),
    ]
    for source in sorted({s for s, _ in groups}):
        keys = [key for key in groups if key[0] == source]
        ratios = [[groups[key][n].get("utility_ratio") for key in keys] for n in counts]
        cells = [
            _num(sum(r) / len(r), 3) if all(v not in (None, "") for v in r) else "–" for r in ratios
        ]
        lines.append(f"| {names.get(source, source)} | " + " | ".join(cells) + " |")
    return lines


def _inference_section(results: Path, figures: Path, rel) -> list[str]:
    info = read_json(results / "inference.json")
    path = plots.plot_inference(results / "inference.csv", figures)
    search = (
        f"coarse-to-fine search from the {info['coarse_step']} grid"
        if info.get("coarse_step")
        else "every grid point evaluated"
    )
    return [
        "## Inferring an expert's preference from demonstrations",
        "",
        f"Error `{info['error']}` of the maximum-likelihood preference (grid step "
        f"{info['grid_step']}, {search}) against the number of demonstration episodes: mean ± "
        f"standard error over up to {info['max_blocks']} disjoint blocks of the "
        f"{info['episodes']} episodes recorded per expert (seed {info['seed']}).",
        "",
        *inference_table(results),
        "",
        f"![inference]({rel(path)})",
    ]


def write_report(out: Path, title: str, env_id: str, notes: list[str]) -> Path:
    """Draw ``out/report.md`` and ``out/figures/`` from whichever results exist in
    ``out/results`` (a section per protocol); ``notes`` are listed under the title."""
    out = Path(out)
    results, figures = out / "results", out / "figures"
    rel = lambda p: os.path.relpath(p, out)  # noqa: E731
    lines = [
        f"# {title}",
        "",
        f"- gpbppo {__version__}, {time.strftime('%Y-%m-%d')}, machine: {machine()}",
        *[f"- {n}" for n in notes],
        "- Returns are undiscounted sums of `w . r_t`, mean ± std over episodes, actions "
        "sampled from the policy unless a section says greedy. The optimum is the exact "
        "optimum of the episodes played (docs/spec.md §5.3); the ceiling, where a table shows "
        "it, that of §5.2.",
        "",
    ]
    sections = [
        ("compare.json", lambda: _compare_section(results, figures, rel, env_id)),
        ("front.json", lambda: _front_section(results, figures, rel)),
        ("granularity.json", lambda: _granularity_section(results, figures, rel, env_id)),
        ("time_shift.json", lambda: _time_shift_section(results, figures, rel)),
        ("region_shift.json", lambda: _region_shift_section(results)),
        ("inference.json", lambda: _inference_section(results, figures, rel)),
    ]
    found = False
    for name, section in sections:
        if (results / name).exists():
            lines += [*section(), ""]
            found = True
    if not found:
        raise ValueError(
            f"{results} holds no results files (run `gpbppo eval ... --out {results}`)"
        )
    return atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
