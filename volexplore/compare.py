"""Planner comparison from a sweep folder (:mod:`volexplore.sweep`): figures and a table.

Per scene, one figure ``coverage_<scene>.png`` with coverage against simulated time and
against path length: for each planner the mean over its seeds as a line and the range
(min to max over seeds) as a band.  A run's curve at ``x`` is the best coverage it had
reached by ``x`` (after a run stops, its last value holds), so runs of different lengths
average on one axis.  3D scenes get ``completeness_<scene>.png`` too, the same curves of the
reconstruction's completeness (measured at the runs' map logs; a curve starts at its first).  ``summary.md`` holds, per scene and planner, mean +- sample standard
deviation over seeds of the simulated time to 90 % coverage (over the runs that reached
it, with how many did not), final coverage, path length, median plan time, minimum
clearance and (3D) completeness.  Only runs with ``status = "ok"`` enter; failed ones are
listed below the table.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from .errors import VolexploreError
from .planners import PLANNERS
from .sweep import PROGRESS_FILE, RUNS_FILE, read_table

COVERAGE_TARGET = 0.9
GRID_POINTS = 200


def load_sweep(folder: Path) -> tuple[list[dict], dict[str, list[dict]]]:
    """The runs of a sweep folder and each run's progress rows (sorted by step)."""
    folder = Path(folder)
    if not (folder / RUNS_FILE).is_file():
        raise VolexploreError(f"{folder} holds no sweep results ({RUNS_FILE} is missing)")
    runs = read_table(folder / RUNS_FILE)
    progress: dict[str, list[dict]] = {}
    for row in read_table(folder / PROGRESS_FILE):
        progress.setdefault(row["run_id"], []).append(row)
    for rows in progress.values():
        rows.sort(key=lambda r: r["step"])
    return runs, progress


def time_to_coverage(progress: list[dict], target: float = COVERAGE_TARGET) -> float | None:
    """The simulated time at which a run first reached ``target`` coverage (None: never)."""
    for row in progress:
        if row["coverage"] is not None and row["coverage"] >= target:
            return row["sim_time_s"]
    return None


def reached_by(progress: list[dict], axis: str, grid: np.ndarray, metric: str = "coverage") -> np.ndarray:
    """The best value of ``metric`` (``"coverage"`` or ``"completeness"``) a run had reached by
    each value of ``grid`` along ``axis`` (``"sim_time_s"`` or ``"path_length_m"``); NaN before
    its first measurement."""
    x = np.array([r[axis] for r in progress], dtype=np.float64)
    value = np.array([r.get(metric) if r.get(metric) is not None else np.nan for r in progress], dtype=np.float64)
    best = np.fmax.accumulate(value) if len(value) else value  # fmax: a NaN (not measured) keeps the best
    index = np.searchsorted(x, grid, side="right") - 1  # x never decreases along a run
    return np.where(index >= 0, best[np.clip(index, 0, None)], np.nan)


def has_metric(progress: dict[str, list[dict]], runs: list[dict], metric: str) -> bool:
    """Whether any of ``runs`` measured ``metric`` (completeness: the 3D runs)."""
    return any(r.get(metric) is not None and np.isfinite(r[metric])
               for run in runs for r in progress.get(run["run_id"], []))


def planner_rank(planner: str) -> int:
    """The planner's place in :data:`volexplore.planners.PLANNERS` (unknown kinds after), which
    fixes its row order and its colour in every figure."""
    order = list(PLANNERS)
    return order.index(planner) if planner in order else len(order)


def ordered(runs: list[dict]) -> list[dict]:
    """Runs by scene (in the order they first appear), then planner (in registry order)."""
    scenes = list(dict.fromkeys(r["scene"] for r in runs))
    return sorted(runs, key=lambda r: (scenes.index(r["scene"]), planner_rank(r["planner"])))


def group(runs: list[dict]) -> dict[str, dict[str, list[dict]]]:
    """Runs by scene, then planner, in :func:`ordered`'s order."""
    out: dict[str, dict[str, list[dict]]] = {}
    for run in ordered(runs):
        out.setdefault(run["scene"], {}).setdefault(run["planner"], []).append(run)
    return out


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(name).stem) or "scene"


def plot_scene(scene: str, by_planner: dict[str, list[dict]], progress: dict[str, list[dict]], path: Path,
               metric: str = "coverage") -> None:
    """``metric`` (coverage, or completeness) against simulated time and against path length,
    mean and range over seeds."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, axis, label in ((axes[0], "sim_time_s", "simulated time [s]"), (axes[1], "path_length_m", "path length [m]")):
        # One common grid per axis, up to the longest run of the scene.
        top = max((r[axis] or 0.0 for runs in by_planner.values() for run in runs for r in progress.get(run["run_id"], [])),
                  default=1.0)
        grid = np.linspace(0.0, max(top, 1e-9), GRID_POINTS)
        for planner, runs in by_planner.items():
            curves = np.array([reached_by(progress[r["run_id"]], axis, grid, metric)
                               for r in runs if progress.get(r["run_id"])])
            if not len(curves):
                continue
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a grid point before every run's first value
                mean, low, high = (100 * f(curves, axis=0) for f in (np.nanmean, np.nanmin, np.nanmax))
            line, = ax.plot(grid, mean, color=f"C{planner_rank(planner)}", label=f"{planner} ({len(curves)} runs)")
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        ax.axhline(100 * COVERAGE_TARGET, color="0.6", linestyle=":", linewidth=1)
        ax.set_xlabel(label)
        ax.set_ylabel(f"{metric} [%]")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    fig.suptitle(f"{scene}: {metric}, mean over seeds (band: min to max)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mean_std(values: list[float | None], scale: float = 1.0, digits: int = 1) -> str:
    """``mean ± std`` (sample standard deviation; 0 for a single value) of the values
    measured, ``-`` if none was."""
    vals = np.array([v for v in values if v is not None], dtype=np.float64) * scale
    if not vals.size:
        return "-"
    std = float(np.std(vals, ddof=1)) if vals.size > 1 else 0.0
    return f"{vals.mean():.{digits}f} ± {std:.{digits}f}"


def table_row(scene: str, planner: str, runs: list[dict], progress: dict[str, list[dict]], total: int) -> str:
    """One line of the Markdown table for the finished runs of one scene and planner."""
    times = [time_to_coverage(progress.get(r["run_id"], [])) for r in runs]
    missed = sum(t is None for t in times)
    if missed == len(runs):
        t90 = f"not reached ({missed}/{len(runs)})"
    else:
        t90 = mean_std(times, digits=0) + (f" (not reached {missed}/{len(runs)})" if missed else "")
    clearance = [r["min_clearance_m"] for r in runs]
    worst = min((c for c in clearance if c is not None), default=None)
    cells = [scene, planner, f"{len(runs)}/{total}", t90, mean_std([r["coverage"] for r in runs], 100),
             mean_std([r["path_length_m"] for r in runs]),
             mean_std([r["plan_time_median_s"] for r in runs], 1000),
             mean_std(clearance, digits=3) + (f" (min {worst:.3f})" if worst is not None else ""),
             mean_std([r["completeness"] for r in runs], 100)]
    return "| " + " | ".join(cells) + " |"


def write_comparison(folder: Path, figdir: Path) -> dict[str, Path]:
    """Figures and ``summary.md`` of the sweep in ``folder``, written into ``figdir``;
    returns the files written (name -> path)."""
    runs, progress = load_sweep(folder)
    figdir = Path(figdir)
    try:
        figdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VolexploreError(f"cannot create the figure folder {figdir}: {exc.strerror or exc}") from exc
    ok = [r for r in runs if r["status"] == "ok"]
    totals = {(r["scene"], r["planner"]): 0 for r in ordered(runs)}
    for r in runs:
        totals[r["scene"], r["planner"]] += 1
    done = group(ok)
    files: dict[str, Path] = {}
    # Figures: one per scene.
    for scene, by_planner in done.items():
        for metric in ("coverage", "completeness"):
            if metric == "completeness" and not has_metric(progress, sum(by_planner.values(), []), metric):
                continue  # a 2D scene
            path = figdir / f"{metric}_{_slug(scene)}.png"
            plot_scene(scene, by_planner, progress, path, metric)
            files[f"{metric}_{scene}"] = path
    # Table: one line per scene and planner; failed runs below.
    lines = [f"# Planner comparison: {Path(folder).name}", "",
             "Mean ± sample standard deviation over seeds of the finished runs; time to "
             f"{COVERAGE_TARGET * 100:.0f} % coverage over the runs that reached it (simulated time).", "",
             f"| scene | planner | runs ok | time to {COVERAGE_TARGET * 100:.0f} % coverage (s) | final coverage (%) "
             "| path length (m) | median plan time (ms) | min clearance (m) | completeness (%) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scene, planner in totals:
        finished = done.get(scene, {}).get(planner, [])
        if finished:
            lines.append(table_row(scene, planner, finished, progress, totals[scene, planner]))
        else:
            lines.append(f"| {scene} | {planner} | 0/{totals[scene, planner]} |" + " - |" * 6)
    failed = [r for r in runs if r["status"] != "ok"]
    if failed:
        lines += ["", "Failed runs:", ""] + [f"- `{r['run_id']}`: {r['error']}" for r in failed]
    files["summary"] = figdir / "summary.md"
    files["summary"].write_text("\n".join(lines) + "\n")
    return files
