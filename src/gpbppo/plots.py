"""Figures drawn from results files only (matplotlib, Agg backend)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpbppo.files import atomic_write_bytes  # noqa: E402
from gpbppo.preferences import format_preference  # noqa: E402
from gpbppo.results_io import columns, read_csv, vector  # noqa: E402


def _save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically (``files.atomic_write_bytes``): a report read
    meanwhile, or a kill, never finds half a PNG."""
    path = Path(path)
    fig.tight_layout()
    try:
        # the format from the suffix, as savefig(path) would choose it
        atomic_write_bytes(
            path, lambda handle: fig.savefig(handle, dpi=120, format=path.suffix[1:])
        )
    finally:
        plt.close(fig)
    return path


def plot_front(results_csv: Path, out: Path) -> list[Path]:
    """K=2: objective 1 vs 2 coloured by w_1. K=3: three projections coloured by the third
    objective, and a 3-D view."""
    rows = read_csv(results_csv)
    points = columns(rows, "objective")
    prefs = columns(rows, "preference")
    out = Path(out)
    if points.shape[1] == 2:
        fig, ax = plt.subplots(figsize=(5, 4.5))
        sc = ax.scatter(points[:, 0], points[:, 1], c=prefs[:, 0], cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, label="preference weight $w_1$")
        ax.set_xlabel("objective 1 reward")
        ax.set_ylabel("objective 2 reward")
        ax.set_title(f"Front over {len(rows)} preferences")
        return [_save(fig, out / "front.png")]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for ax, (i, j, c) in zip(axes, ((0, 1, 2), (0, 2, 1), (1, 2, 0)), strict=True):
        sc = ax.scatter(points[:, i], points[:, j], c=points[:, c], cmap="viridis", s=6)
        fig.colorbar(sc, ax=ax, label=f"objective {c + 1} reward")
        ax.set_xlabel(f"objective {i + 1}")
        ax.set_ylabel(f"objective {j + 1}")
    paths = [_save(fig, out / "front_projections.png")]
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(points[:, 0], points[:, 1], points[:, 2], c=points[:, 2], cmap="viridis", s=4)
    ax.set_xlabel("objective 1")
    ax.set_ylabel("objective 2")
    ax.set_zlabel("objective 3")
    paths.append(_save(fig, out / "front_3d.png"))
    return paths


def plot_compare(results_csv: Path, out: Path) -> Path:
    """Bars of the mean return ± std per preference, GPB PPO beside standard PPO."""
    rows = read_csv(results_csv)
    prefs = columns(rows, "preference")
    labels = list(dict.fromkeys(format_preference(p) for p in prefs))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(max(6, len(labels) * 0.9), 4))
    for m, method in enumerate(methods):
        xs, means, stds = [], [], []
        for row, p in zip(rows, prefs, strict=True):
            if row["method"] == method:
                xs.append(labels.index(format_preference(p)))
                means.append(row["return_mean"])
                stds.append(row["return_std"])
        ax.bar(
            np.array(xs) + m * width,
            means,
            width,
            yerr=stds,
            capsize=2,
            label={"gpb": "GPB PPO", "ppo": "standard PPO"}.get(method, method),
        )
    ax.set_xticks(np.arange(len(labels)) + width * (len(methods) - 1) / 2, labels, rotation=45)
    ax.set_ylabel("mean return")
    ax.legend()
    return _save(fig, Path(out) / "compare.png")


def plot_granularity(results_csv: Path, out: Path) -> Path:
    """Mean return per preference index for each model, with ± std bands."""
    rows = read_csv(results_csv)
    series = defaultdict(list)
    for row in rows:
        series[row["model"]].append((row["index"], row["return_mean"], row["return_std"]))
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, values in series.items():
        idx, mean, std = (np.array(v) for v in zip(*sorted(values), strict=True))
        ax.plot(idx, mean, label=f"sampling {name}", lw=1)
        ax.fill_between(idx, mean - std, mean + std, alpha=0.15)
    ax.set_xlabel("preference index (0.01 grid)")
    ax.set_ylabel("mean return")
    ax.legend()
    return _save(fig, Path(out) / "granularity.png")


def plot_time_shift(results_csv: Path, out: Path) -> list[Path]:
    """Per period: cumulative objective rewards and cumulative return over time (sequence 0),
    GPB PPO (solid) vs standard PPO (dashed)."""
    rows = read_csv(results_csv)
    paths = []
    for period in sorted({int(r["period"]) for r in rows}):
        sub = [r for r in rows if int(r["period"]) == period and int(r["sequence"]) == 0]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
        for method, style in (("gpb", "-"), ("ppo", "--")):
            mrows = [r for r in sub if r["method"] == method]
            if not mrows:
                continue
            steps = np.array([r["step"] for r in mrows])
            cum = columns(mrows, "cumulative_objective")
            for k in range(cum.shape[1]):
                a1.plot(steps, cum[:, k], style, color=f"C{k}", label=f"{method} objective {k + 1}")
            a2.plot(
                steps,
                [r["cumulative_return"] for r in mrows],
                style,
                color="k",
                label={"gpb": "GPB PPO", "ppo": "standard PPO"}[method],
            )
        for step in range(period, int(max(r["step"] for r in sub)), period):
            for ax in (a1, a2):
                ax.axvline(step + 0.5, color="grey", lw=0.5, ls=":")
        a1.set_xlabel("time step")
        a1.set_ylabel("cumulative objective reward")
        a1.legend(fontsize=7)
        a2.set_xlabel("time step")
        a2.set_ylabel("cumulative return")
        a2.legend()
        fig.suptitle(f"Preference changes every {period} steps")
        paths.append(_save(fig, Path(out) / f"time_shift_P{period}.png"))
    return paths


def plot_inference(results_csv: Path, out: Path) -> Path:
    """Preference-inference error against the number of demonstration episodes, one line per
    demonstrator (GPB itself, standard PPO) averaged over preferences, with the per-preference
    lines faint."""
    rows = read_csv(results_csv)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    colours = {"gpb": "tab:blue", "ppo": "tab:orange"}
    labels = {"gpb": "demos by GPB PPO itself", "ppo": "demos by standard PPO experts"}
    by_source: dict[str, dict[tuple, list]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by_source[r["source"]][tuple(vector(r, "preference"))].append((r["demos"], r["error_mean"]))
    for source, curves in sorted(by_source.items()):
        counts = sorted({n for curve in curves.values() for n, _ in curve})
        for curve in curves.values():
            n, e = zip(*sorted(curve), strict=True)
            ax.plot(n, e, color=colours.get(source), alpha=0.2, lw=1)
        mean = [np.mean([e for c in curves.values() for m, e in c if m == n]) for n in counts]
        ax.plot(counts, mean, "o-", color=colours.get(source), label=labels.get(source, source))
    ax.set_xscale("log")
    ticks = sorted({int(r["demos"]) for r in rows})
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set_xlabel("demonstration episodes")
    ax.set_ylabel("error $\\|\\hat w - w\\|_1 / 2$")
    ax.set_ylim(bottom=0)
    ax.legend()
    ax.set_title("Inferring the expert's preference")
    return _save(fig, Path(out) / "inference.png")


def plot_arms(arms_csv: Path, out: Path) -> Path:
    """An ablation's arms (``scale.sweep_report``'s ``arms.csv``): the paired fraction of the
    optimum at each preference, mean over seeds with its 95% interval, one marker per arm."""
    rows = read_csv(arms_csv)
    labels = [
        c.removeprefix("fraction@")
        for c in rows[0]
        if c.startswith("fraction@") and not c.endswith("_ci")
    ]
    x = np.arange(len(labels))
    offset = 0.6 / max(len(rows), 1)
    fig, ax = plt.subplots(figsize=(max(6, len(labels) * 1.2), 4))
    for i, row in enumerate(rows):
        means = np.array([row[f"fraction@{w}"] for w in labels], float)
        half = np.array([row[f"fraction@{w}_ci"] or 0.0 for w in labels], float)
        ax.errorbar(
            x + (i - (len(rows) - 1) / 2) * offset,
            100 * means,
            yerr=100 * half,
            fmt="o",
            capsize=3,
            label=f"{row['arm']} ({int(row['seeds'])} seeds)",
        )
    ax.set_xticks(x, labels)
    ax.set_xlabel("preference")
    ax.set_ylabel("% of the exact optimum (paired)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, Path(out))


def _span(points) -> float:
    """The range of the fractions of ``points`` ``[(step, %, se), ...]``."""
    return max(p[1] for p in points) - min(p[1] for p in points)


def plot_curve(curve_csv: Path, out: Path) -> Path:
    """A learning curve (``experiments.curve``'s ``curve.csv``): the paired % of the optimum
    against the training steps, one line per preference with its ±1.96 standard-error band,
    and the mean over the preferences in black. Where the first checkpoint (an untrained
    policy, typically) lies far below the rest, so that the whole range would flatten the
    trained part, a second panel shows the checkpoints after the first on their own scale."""
    rows = read_csv(curve_csv)
    series: dict[str, list[tuple]] = defaultdict(list)
    for row in rows:
        if row.get("fraction_of_optimum") in (None, ""):
            continue  # no optimum defined at that preference (every item out of reach)
        se = row.get("fraction_of_optimum_se")
        se = 0.0 if se in (None, "") else float(se)
        label = format_preference(vector(row, "preference"))
        series[label].append((row["step"], 100 * float(row["fraction_of_optimum"]), 100 * se))
    points = [p for values in series.values() for p in values]
    first = min((p[0] for p in points), default=0.0)
    later = [p for p in points if p[0] > first]
    zoom = len({p[0] for p in later}) >= 2 and _span(points) > 3 * max(_span(later), 1e-9)
    fig, axes = plt.subplots(1, 2 if zoom else 1, figsize=(11 if zoom else 7, 4.2), squeeze=False)
    for ax in axes[0]:
        by_step: dict[float, list[float]] = defaultdict(list)
        for label, values in series.items():
            steps, fraction, se = (np.array(v) for v in zip(*sorted(values), strict=True))
            ax.plot(steps, fraction, lw=1, label=label)
            ax.fill_between(steps, fraction - 1.96 * se, fraction + 1.96 * se, alpha=0.15)
            for s, f in zip(steps, fraction, strict=True):
                by_step[float(s)].append(float(f))
        if by_step:
            steps = sorted(by_step)
            ax.plot(steps, [np.mean(by_step[s]) for s in steps], "k-o", lw=2, ms=3, label="mean")
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("% of the exact optimum (paired)")
    axes[0][0].legend(fontsize="x-small", ncol=2)
    if zoom:
        ax = axes[0][1]
        low = min(p[1] - 1.96 * p[2] for p in later)
        high = max(p[1] + 1.96 * p[2] for p in later)
        pad = 0.05 * (high - low) + 0.1
        ax.set_xlim(min(p[0] for p in later), max(p[0] for p in later))
        ax.set_ylim(low - pad, high + pad)
        ax.set_title("after the first checkpoint", fontsize="small")
    return _save(fig, Path(out) / "curve.png")
