"""Read a run's ``.rrd`` back offline and draw the paper's figures from it.

:func:`read_recording` uses ``rerun.chunk.RrdReader`` (no viewer, no dataframe API)
and pyarrow: it streams the chunks of the recording's entities ``metrics/*``,
``map/*`` (2D snapshots), ``world/robot`` (poses), ``world/map/tsdf_points`` (3D)
and ``__properties/*`` (configuration) and decodes their Arrow columns.

:func:`write_report` writes ``fig5.png`` (Fig. 5: entropy sum, average entropy,
TSDF vs seen cells over simulated time), ``coverage.png``, ``snapshots.png``
(2D runs: mean and variance at ~25/50/75/100 % of the run, like Figs. 3-4) or
``topdown.png`` (3D runs: the last TSDF points seen from above, coloured by
variance), ``summary.md`` and ``summary.json``.

:func:`view` opens the Rerun viewer on a file.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .errors import VolexploreError

__all__ = ["Series", "MapSnapshot", "PointSnapshot", "Recording", "read_recording", "write_report",
           "summarize", "view"]

_RRD_MAGIC = b"RRF2"
_SCALARS = "Scalars:scalars"


@dataclass
class Series:
    """One metric: ``values[i]`` was logged at ``step[i]`` / ``sim_time[i]`` seconds
    (NaN where no sim_time was set), sorted by step."""

    step: np.ndarray
    sim_time: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.values)

    @property
    def last(self) -> float:
        return float(self.values[-1])


@dataclass
class MapSnapshot:
    """A logged 2D map: RGB images (row 0 = largest y) as drawn by the recorder."""

    step: int
    sim_time: float
    mean_rgb: np.ndarray
    variance_rgb: np.ndarray
    extent: tuple[float, float, float, float] | None = None
    mean_limit: float | None = None
    log10_variance_range: tuple[float, float] | None = None
    robot_xy: tuple[float, float] | None = None
    frontiers: np.ndarray | None = None  #: (N, 3) frontier points logged with the map
    frontier_colors: np.ndarray | None = None  #: (N, 3) uint8, by cluster
    target: np.ndarray | None = None  #: (M, 3) the global layer's target cluster at this step
    viewpoints: np.ndarray | None = None  #: (K, 3) its viewpoints
    tour: np.ndarray | None = None  #: (T, 3) the tour's stops, the robot first (``frontier.order = "tour"``)


@dataclass
class PointSnapshot:
    """The TSDF voxel centres of a logged 3D map."""

    step: int
    sim_time: float
    positions: np.ndarray
    colors: np.ndarray | None
    variances: np.ndarray | None


@dataclass
class Recording:
    """What :func:`read_recording` found in a file."""

    path: Path
    application_id: str
    recording_id: str
    config: dict
    metrics: dict[str, Series]
    two_d: bool | None = None
    complete: bool = True
    snapshots: list[MapSnapshot] = field(default_factory=list)
    points: PointSnapshot | None = None
    robot: Series | None = None  # values: (N, 3) body positions

    def series(self, name: str) -> Series | None:
        return self.metrics.get(name)


# --------------------------------------------------------------------------- reading


def _check_file(path: Path) -> None:
    if not path.exists():
        raise VolexploreError(f"recording {str(path)!r} does not exist")
    if not path.is_file():
        raise VolexploreError(f"recording {str(path)!r} is not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise VolexploreError(f"cannot read recording {str(path)!r}: {exc.strerror or exc}") from None
    if head != _RRD_MAGIC:
        raise VolexploreError(f"{str(path)!r} is not a Rerun .rrd file (empty, truncated or another format)")


def _timeline(rb: pa.RecordBatch, name: str, scale: float) -> np.ndarray:
    if name not in rb.schema.names:
        return np.full(rb.num_rows, np.nan)
    col = rb.column(name).cast(pa.int64())
    out = col.to_numpy(zero_copy_only=False).astype(np.float64)
    if col.null_count:
        out[np.asarray(col.is_null())] = np.nan
    return out * scale


def _row_values(col: pa.Array, i: int) -> np.ndarray | None:
    """The values of row ``i`` of a ``list<T>`` column (``None`` if null)."""
    scalar = col[i]
    if not scalar.is_valid:
        return None
    return scalar.values


def _row_numeric(col: pa.Array, i: int) -> np.ndarray | None:
    vals = _row_values(col, i)
    if vals is None:
        return None
    if pa.types.is_fixed_size_list(vals.type) or pa.types.is_list(vals.type):
        width = vals.type.list_size if pa.types.is_fixed_size_list(vals.type) else None
        flat = vals.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(-1, width) if width else flat
    return vals.to_numpy(zero_copy_only=False)


def _image(rb: pa.RecordBatch, i: int) -> np.ndarray | None:
    buf = _row_values(rb.column("Image:buffer"), i)
    fmt = _row_values(rb.column("Image:format"), i)
    if buf is None or fmt is None or len(buf) == 0 or len(fmt) == 0:
        return None
    data = buf[0].values.to_numpy(zero_copy_only=False)
    f = fmt[0].as_py()
    w, h = int(f["width"]), int(f["height"])
    if w * h == 0 or data.size % (w * h):
        return None
    ch = data.size // (w * h)
    return data.reshape(h, w, ch) if ch > 1 else data.reshape(h, w)


def _json_property(rb: pa.RecordBatch, name: str) -> Any:
    if name not in rb.schema.names:
        return None
    vals = _row_values(rb.column(name), rb.num_rows - 1)
    return None if vals is None or len(vals) == 0 else vals[0].as_py()


def _stream_chunks(path: Path):
    import rerun.chunk as rrc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "RRD file has no footer" for unfinished recordings
        try:
            reader = rrc.RrdReader(path)
            recordings = reader.recordings()
        except Exception as exc:  # noqa: BLE001 - rerun raises RuntimeError/ValueError
            raise VolexploreError(f"cannot read recording {str(path)!r}: {exc}") from None
        if not recordings:
            raise VolexploreError(f"{str(path)!r} holds no recording")
        entry = recordings[0]
        try:
            reader.store(store=entry)
            complete = True
        except Exception:  # noqa: BLE001 - no footer: the writer did not close the file
            complete = False
        stream = reader.stream(store=entry).filter(
            content=["/metrics/**", "/map/**", "/world/robot", "/world/map/tsdf_points", "/world/map/frontiers",
                     "/world/goal/**", "/__properties/**"])
        chunks = []
        try:
            for chunk in stream:
                chunks.append(chunk)
        except Exception as exc:  # noqa: BLE001 - truncated file: keep what was read
            if not chunks:
                raise VolexploreError(f"cannot read recording {str(path)!r}: {exc}") from None
            complete = False
    return entry, chunks, complete


def _rgb(packed: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) uint8 colours from Rerun's packed RGBA (one colour repeats for all)."""
    c = packed.astype(np.uint32)
    colors = np.stack([(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255], axis=1).astype(np.uint8)
    return np.repeat(colors, n, axis=0) if len(colors) == 1 and n > 1 else colors


def _latest(parts: dict[int, tuple[np.ndarray, np.ndarray | None]], step: int) -> tuple:
    """The entry logged last at or before ``step``, (None, None) if none."""
    before = [s for s in parts if s <= step]
    return parts[max(before)] if before else (None, None)


def read_recording(path: str | Path) -> Recording:
    """Read the metrics, configuration and map snapshots of a recording written by
    :class:`volexplore.recorder.Recorder`.

    Raises:
        VolexploreError: the file is missing, not an ``.rrd`` file, unreadable, or
            holds no ``metrics/*`` series.
    """
    path = Path(path)
    _check_file(path)
    entry, chunks, complete = _stream_chunks(path)

    metric_parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    robot_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    images: dict[str, dict[int, tuple[float, np.ndarray]]] = {"mean": {}, "variance": {}}
    infos: dict[int, dict] = {}
    points: PointSnapshot | None = None
    config: dict | None = None
    two_d: bool | None = None
    # step -> (positions, colors): frontier points (map rate), the goal's target and viewpoints
    goal_parts: dict[str, dict[int, tuple[np.ndarray, np.ndarray | None]]] = {
        "frontiers": {}, "target": {}, "viewpoints": {}, "tour": {}}

    for chunk in chunks:
        ent = chunk.entity_path
        rb = chunk.to_record_batch()
        if rb.num_rows == 0:
            continue
        names = rb.schema.names
        steps = _timeline(rb, "step", 1.0)
        times = _timeline(rb, "sim_time", 1e-9)
        if ent.startswith("/metrics/") and _SCALARS in names:
            col = rb.column(_SCALARS)
            vals = np.array([np.nan if (v := _row_numeric(col, i)) is None or len(v) == 0 else float(v[0])
                             for i in range(rb.num_rows)])
            ok = ~np.isnan(steps)
            metric_parts.setdefault(ent[len("/metrics/"):], []).append((steps[ok], times[ok], vals[ok]))
        elif ent == "/world/robot" and "Transform3D:translation" in names:
            col = rb.column("Transform3D:translation")
            for i in range(rb.num_rows):
                t = _row_numeric(col, i)
                if t is not None and len(t) and not np.isnan(steps[i]):
                    robot_parts.append((steps[i:i + 1], times[i:i + 1], t.reshape(1, 3).astype(np.float64)))
        elif ent in ("/map/mean", "/map/variance") and "Image:buffer" in names:
            kind = ent.rsplit("/", 1)[1]
            for i in range(rb.num_rows):
                img = _image(rb, i)
                if img is not None and not np.isnan(steps[i]):
                    images[kind][int(steps[i])] = (float(times[i]), img)
        elif ent == "/map/info":
            for i in range(rb.num_rows):
                if np.isnan(steps[i]):
                    continue
                info = {}
                for key in ("extent", "mean_limit", "log10_variance_range", "robot_xy"):
                    if key in names and (v := _row_numeric(rb.column(key), i)) is not None and len(v):
                        info[key] = v.astype(np.float64)
                infos[int(steps[i])] = info
        elif ent == "/world/map/tsdf_points" and "Points3D:positions" in names:
            i = rb.num_rows - 1
            pos = _row_numeric(rb.column("Points3D:positions"), i)
            if pos is None:
                continue
            step = -1 if np.isnan(steps[i]) else int(steps[i])
            if points is not None and step < points.step:
                continue
            colors = None
            if "Points3D:colors" in names and (c := _row_numeric(rb.column("Points3D:colors"), i)) is not None:
                colors = _rgb(c, len(pos) // 3)
            var = None
            if "variance" in names and (v := _row_numeric(rb.column("variance"), i)) is not None and len(v) == len(pos):
                var = v.astype(np.float64)
            points = PointSnapshot(step, float(times[i]), pos.reshape(-1, 3).astype(np.float64), colors, var)
        elif ent in ("/world/map/frontiers", "/world/goal/target", "/world/goal/viewpoints") \
                and "Points3D:positions" in names:
            kind = ent.rsplit("/", 1)[1]
            for i in range(rb.num_rows):
                pos = _row_numeric(rb.column("Points3D:positions"), i)
                if pos is None or np.isnan(steps[i]):
                    continue
                colors = None
                if "Points3D:colors" in names and (c := _row_numeric(rb.column("Points3D:colors"), i)) is not None:
                    colors = _rgb(c, len(pos) // 3)
                goal_parts[kind][int(steps[i])] = (pos.reshape(-1, 3).astype(np.float64), colors)
        elif ent == "/world/goal/tour" and "LineStrips3D:strips" in names:
            for i in range(rb.num_rows):
                strips = _row_values(rb.column("LineStrips3D:strips"), i)
                if strips is None or np.isnan(steps[i]):
                    continue
                pos = strips.flatten().flatten().to_numpy(zero_copy_only=False) if len(strips) else np.zeros(0)
                goal_parts["tour"][int(steps[i])] = (pos.reshape(-1, 3).astype(np.float64), None)
        elif ent == "/__properties/config":
            text = _json_property(rb, "json")
            if text is not None:
                try:
                    config = json.loads(text)
                except ValueError:
                    raise VolexploreError(f"the configuration stored in {str(path)!r} is not valid JSON") from None
        elif ent == "/__properties/volexplore":
            v = _json_property(rb, "two_d")
            if v is not None:
                two_d = bool(v)

    metrics: dict[str, Series] = {}
    for name, parts in metric_parts.items():
        s = np.concatenate([p[0] for p in parts])
        if not len(s):
            continue
        order = np.argsort(s, kind="stable")
        metrics[name] = Series(s[order].astype(np.int64), np.concatenate([p[1] for p in parts])[order],
                               np.concatenate([p[2] for p in parts])[order])
    if not metrics:
        raise VolexploreError(f"recording {str(path)!r} holds no metrics (no metrics/* series): "
                              "not a volexplore run, or it stopped before its first step")
    robot = None
    if robot_parts:
        s = np.concatenate([p[0] for p in robot_parts])
        order = np.argsort(s, kind="stable")
        robot = Series(s[order].astype(np.int64), np.concatenate([p[1] for p in robot_parts])[order],
                       np.concatenate([p[2] for p in robot_parts])[order])

    snapshots = []
    for step in sorted(set(images["mean"]) & set(images["variance"])):
        t, mean_img = images["mean"][step]
        info = infos.get(step, {})
        ext = info.get("extent")
        vr = info.get("log10_variance_range")
        ml = info.get("mean_limit")
        rxy = info.get("robot_xy")
        at = {kind: _latest(parts, step) for kind, parts in goal_parts.items()}
        snapshots.append(MapSnapshot(
            step=step, sim_time=t, mean_rgb=mean_img, variance_rgb=images["variance"][step][1],
            extent=None if ext is None or len(ext) != 4 else tuple(float(x) for x in ext),
            mean_limit=None if ml is None else float(ml[0]),
            log10_variance_range=None if vr is None or len(vr) != 2 else (float(vr[0]), float(vr[1])),
            robot_xy=None if rxy is None or len(rxy) != 2 else (float(rxy[0]), float(rxy[1])),
            frontiers=at["frontiers"][0], frontier_colors=at["frontiers"][1], target=at["target"][0],
            viewpoints=at["viewpoints"][0], tour=at["tour"][0]))

    return Recording(path=path, application_id=entry.application_id, recording_id=entry.recording_id,
                     config=config if config is not None else {}, metrics=metrics, two_d=two_d,
                     complete=complete, snapshots=snapshots, points=points, robot=robot)


# --------------------------------------------------------------------------- summary


def _last(rec: Recording, name: str) -> float | None:
    s = rec.metrics.get(name)
    if s is None or not len(s):
        return None
    v = float(s.values[-1])
    return v if math.isfinite(v) else None


def summarize(rec: Recording) -> dict[str, Any]:
    """Final values of a run (``None`` where a metric was not logged)."""
    steps = np.unique(np.concatenate([s.step for s in rec.metrics.values()]))
    times = np.concatenate([s.sim_time for s in rec.metrics.values()])
    times = times[np.isfinite(times)]
    plan = rec.metrics.get("plan_time_s")
    plan_vals = plan.values[np.isfinite(plan.values)] if plan is not None else np.zeros(0)
    tsdf, seen = _last(rec, "tsdf_cells"), _last(rec, "seen_cells")
    sequence = rec.config.get("command") == "map"  # a sequence's records are its frames, from 0
    return {
        "recording": str(rec.path),
        "complete": rec.complete,
        # an exploration's motions (its step 0 is the start, before the first motion), as its
        # run summary counts them; a sequence's frames
        "steps": int(len(steps)) if sequence else int(steps[-1]),
        "last_step": int(steps[-1]),
        "sim_time_s": float(times.max()) if len(times) else None,
        "coverage": _last(rec, "coverage"),
        "entropy": _last(rec, "entropy"),
        "average_entropy": _last(rec, "average_entropy"),
        "tsdf_cells": None if tsdf is None else int(round(tsdf)),
        "seen_cells": None if seen is None else int(round(seen)),
        "median_plan_time_s": float(np.median(plan_vals)) if len(plan_vals) else None,
        "path_length_m": _last(rec, "path_length_m"),
        "accuracy_m": _last(rec, "accuracy_m"),
        "completeness": _last(rec, "completeness"),
        "map_bytes": _last(rec, "map_bytes"),
        "seen_volume_m3": _last(rec, "seen_volume_m3"),
    }


_SUMMARY_ROWS = [
    ("steps", "Steps (an exploration's motions; a sequence's frames)", "", "{:d}"),
    ("sim_time_s", "Simulated time", "s", "{:.1f}"),
    ("coverage", "Coverage (final)", "", "{:.4f}"),
    ("entropy", "Entropy sum over TSDF cells (final)", "nats", "{:.6g}"),
    ("average_entropy", "Average entropy per TSDF cell (final)", "nats", "{:.6g}"),
    ("tsdf_cells", "TSDF cells (final)", "", "{:d}"),
    ("seen_cells", "Seen cells (final)", "", "{:d}"),
    ("median_plan_time_s", "Median plan time", "s", "{:.4g}"),
    ("path_length_m", "Path length (final)", "m", "{:.2f}"),
    ("accuracy_m", "Accuracy: mean distance of the extracted surface to the ground truth (final)", "m", "{:.4f}"),
    ("completeness", "Completeness: observable surface within two voxels (final)", "", "{:.4f}"),
    ("map_bytes", "Map memory (final)", "bytes", "{:.4g}"),
    ("seen_volume_m3", "Seen volume (final)", "m^3", "{:.4g}"),
]


_QUALITY_KEYS = ("accuracy_m", "completeness", "map_bytes", "seen_volume_m3")


def _summary_md(summary: dict, rec: Recording) -> str:
    lines = [f"# Run summary: `{rec.path.name}`", ""]
    if not rec.complete:
        lines += ["**Warning:** the recording was not closed properly (no footer); values are from what was "
                  "written.", ""]
    lines += ["| Quantity | Value | Unit |", "|---|---:|---|"]
    for key, label, unit, fmt in _SUMMARY_ROWS:
        v = summary.get(key)
        if v is None and key in _QUALITY_KEYS:
            continue  # a 2D run: no reconstruction quality
        lines.append(f"| {label} | {'n/a' if v is None else fmt.format(v)} | {unit} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _time_axis(rec: Recording, s: Series) -> tuple[np.ndarray, str]:
    if len(s.sim_time) and np.isfinite(s.sim_time).all():
        return s.sim_time, "simulated time [s]"
    return s.step.astype(np.float64), "step"


def _plot_series(ax, rec: Recording, name: str, label: str, scale: float = 1.0, **kw) -> str | None:
    s = rec.metrics.get(name)
    if s is None or not len(s):
        return None
    x, xlabel = _time_axis(rec, s)
    ax.plot(x, s.values * scale, label=label, linewidth=1.8, **kw)
    return xlabel


def _missing(ax, name: str) -> None:
    ax.text(0.5, 0.5, f"'{name}' not logged", ha="center", va="center", transform=ax.transAxes, color="0.4")


def _fig5(rec: Recording, out: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    xlabel = "simulated time [s]"
    ax = axes[0]
    xl = _plot_series(ax, rec, "entropy", "entropy", color="C0")
    if xl is None:
        _missing(ax, "entropy")
    ax.set_title("Entropy sum over TSDF cells")
    ax.set_ylabel(r"$H(\mathbf{m}\,|\,\mathbf{z}_{1:t})$ [nats]")
    xlabel = xl or xlabel
    ax = axes[1]
    xl = _plot_series(ax, rec, "average_entropy", "average entropy", color="C1")
    if xl is None:
        _missing(ax, "average_entropy")
    ax.set_title("Average entropy per TSDF cell")
    ax.set_ylabel(r"$H(\mathbf{m}\,|\,\mathbf{z}_{1:t})\,/\,|\mathbf{m}|$ [nats/cell]")
    ax = axes[2]
    a = _plot_series(ax, rec, "tsdf_cells", "TSDF cells (stored)", color="C2")
    b = _plot_series(ax, rec, "seen_cells", "seen cells (explored)", color="C3", linestyle="--")
    if a is None and b is None:
        _missing(ax, "tsdf_cells / seen_cells")
    else:
        ax.legend(loc="upper left")
    ax.set_title("TSDF cells vs seen cells")
    ax.set_ylabel("number of cells")
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Entropy and cell storage over the run ({rec.path.name})", fontsize=12)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _coverage(rec: Recording, out: Path) -> None:
    """Coverage (and, in 3D, the completeness logged at the map rate) against simulated
    time and against the robot's path length."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
    s = rec.metrics.get("coverage")
    done = rec.metrics.get("completeness")
    path = rec.metrics.get("path_length_m")
    if s is None or not len(s):
        for ax in axes:
            _missing(ax, "coverage")
        axes[0].set_xlabel("simulated time [s]")
        axes[1].set_xlabel("path length [m]")
    else:
        v = s.values[np.isfinite(s.values)]
        percent = len(v) > 0 and v.min() >= 0.0 and v.max() <= 1.0
        scale = 100.0 if percent else 1.0
        xl = _plot_series(axes[0], rec, "coverage", "coverage", scale=scale, color="C0")
        axes[0].set_xlabel(xl)
        if done is not None and len(done):
            _plot_series(axes[0], rec, "completeness", "completeness (surface)", scale=100.0, color="C2",
                         marker="o", linestyle="none")
        if path is None or not len(path):
            _missing(axes[1], "path_length_m")
        else:
            # the path length at each logged step (both are logged every step)
            at = np.interp(s.step, path.step, path.values)
            axes[1].plot(at, s.values * scale, label="coverage", linewidth=1.8, color="C0")
            if done is not None and len(done):
                axes[1].plot(np.interp(done.step, path.step, path.values), done.values * 100.0, "o", color="C2",
                             label="completeness (surface)")
        axes[1].set_xlabel("path length [m]")
        for ax in axes:
            ax.set_ylabel(("coverage, completeness [%]" if done is not None and len(done) else
                           "coverage [% of the explorable space]") if percent else "coverage")
            if percent:
                ax.set_ylim(0, 100)
            if done is not None and len(done):
                ax.legend(loc="lower right")
    axes[0].set_title("Coverage over time")
    axes[1].set_title("Coverage over the path driven")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _quality(rec: Recording, out: Path) -> None:
    """3D runs: accuracy and completeness over time, the map's memory against the seen volume,
    and the planning time against the step number (which a map's growth must not raise)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2), constrained_layout=True)
    xl = _plot_series(axes[0], rec, "accuracy_m", "accuracy", scale=1000.0, color="C3", marker="o")
    axes[0].set_ylabel("mean distance to the ground truth [mm]")
    axes[0].set_title("Accuracy of the extracted surface")
    _plot_series(axes[1], rec, "completeness", "completeness", scale=100.0, color="C2", marker="o")
    axes[1].set_ylabel("observable surface within two voxels [%]")
    axes[1].set_ylim(0, 100)
    axes[1].set_title("Completeness")
    for ax in axes[:2]:
        ax.set_xlabel(xl or "simulated time [s]")
    mem, vol = rec.metrics.get("map_bytes"), rec.metrics.get("seen_volume_m3")
    if mem is None or vol is None or not len(mem):
        _missing(axes[2], "map_bytes / seen_volume_m3")
    else:
        steps = np.intersect1d(mem.step, vol.step)
        m = mem.values[np.isin(mem.step, steps)]
        v = vol.values[np.isin(vol.step, steps)]
        axes[2].plot(v, m / 2 ** 20, "o-", color="C0")
        axes[2].set_xlabel("seen volume [m^3]")
        axes[2].set_ylabel("map memory [MiB]")
    axes[2].set_title("Map memory against the seen volume")
    plan = rec.metrics.get("plan_time_s")
    if plan is None or not len(plan):
        _missing(axes[3], "plan_time_s")
    else:
        axes[3].plot(plan.step, plan.values * 1000.0, ".", color="0.6", markersize=2, label="a step")
        width = 50
        if len(plan) >= width:  # the median of each run of 50 planned steps
            k = len(plan) // width * width
            axes[3].plot(plan.step[:k].reshape(-1, width).mean(axis=1),
                         np.median(plan.values[:k].reshape(-1, width), axis=1) * 1000.0, "o-", color="C1",
                         label=f"median of {width}")
        axes[3].set_yscale("log")
        axes[3].legend(loc="upper right")
        axes[3].set_xlabel("step")
        axes[3].set_ylabel("planning time [ms]")
    axes[3].set_title("Planning time against the step number")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Reconstruction quality over the run ({rec.path.name})", fontsize=12)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _when(sim_time: float, step: int) -> str:
    if not math.isfinite(sim_time):
        return f"step {step}"
    return f"t = {sim_time:.1f} s" if sim_time < 100 else f"t = {sim_time:.0f} s"


def _pick(snapshots: list, fractions=(0.25, 0.5, 0.75, 1.0)) -> list:
    if len(snapshots) <= len(fractions):
        return list(snapshots)
    t = np.array([s.sim_time if math.isfinite(s.sim_time) else s.step for s in snapshots], np.float64)
    t0, t1 = t[0], t[-1]
    chosen: list[int] = []
    for f in fractions:
        target = t0 + f * (t1 - t0)
        order = np.argsort(np.abs(t - target), kind="stable")
        idx = next((int(i) for i in order if int(i) not in chosen), int(order[0]))
        chosen.append(idx)
    return [snapshots[i] for i in sorted(chosen)]


def _snapshots(rec: Recording, out: Path) -> None:
    from matplotlib.colors import ListedColormap, Normalize

    from .recorder import MEAN_LUT, VARIANCE_LUT

    plt = _plt()
    snaps = _pick(rec.snapshots)
    n = len(snaps)
    rows = 1 if n <= 2 else 2
    per_row = math.ceil(n / rows)
    h, w = snaps[0].mean_rgb.shape[:2]
    aspect = w / max(h, 1)
    panel_w = 3.6
    fig, axes = plt.subplots(rows, 2 * per_row, figsize=(2 * per_row * panel_w + 0.5,
                                                         rows * (0.72 * panel_w / aspect + 1.1)),
                             squeeze=False, constrained_layout=True)
    mean_cmap = ListedColormap(MEAN_LUT / 255.0)
    var_cmap = ListedColormap(VARIANCE_LUT / 255.0)
    for k in range(rows * per_row):
        r, c = divmod(k, per_row)
        ax_m, ax_v = axes[r, 2 * c], axes[r, 2 * c + 1]
        if k >= n:
            ax_m.axis("off")
            ax_v.axis("off")
            continue
        s = snaps[k]
        ext = s.extent
        kw = dict(extent=ext, origin="upper", interpolation="nearest") if ext else dict(interpolation="nearest")
        when = _when(s.sim_time, s.step)
        for ax, img, title in ((ax_m, s.mean_rgb, f"TSDF mean, {when}"), (ax_v, s.variance_rgb, f"variance, {when}")):
            ax.imshow(img, **kw)
            ax.set_title(title, fontsize=10)
            if ext:
                ax.set_xlabel("x [m]")
                ax.set_ylabel("y [m]")
            else:
                ax.set_xticks([])
                ax.set_yticks([])
            if s.robot_xy is not None and ext:
                ax.plot(*s.robot_xy, "o", color="#28c83c", markersize=7, markeredgecolor="k")
        if ext:  # the global layer on the mean panel: clusters, the goal and its viewpoints
            if s.frontiers is not None and len(s.frontiers):
                ax_m.scatter(s.frontiers[:, 0], s.frontiers[:, 1], s=2, linewidths=0,
                             c=s.frontier_colors / 255.0 if s.frontier_colors is not None else "orange")
            if s.target is not None and len(s.target):
                ax_m.scatter(s.target[:, 0], s.target[:, 1], s=14, marker="x", color="#ff3c3c", linewidths=1)
            if s.tour is not None and len(s.tour) >= 2:
                ax_m.plot(s.tour[:, 0], s.tour[:, 1], "-", color="#ffc800", linewidth=1.0)
            if s.viewpoints is not None and len(s.viewpoints):
                ax_m.scatter(s.viewpoints[:, 0], s.viewpoints[:, 1], s=10, marker="s", color="#28c83c",
                             edgecolors="k", linewidths=0.3)
        if s.mean_limit is not None:
            sm = plt.cm.ScalarMappable(Normalize(-s.mean_limit, s.mean_limit), mean_cmap)
            fig.colorbar(sm, ax=ax_m, fraction=0.046, pad=0.02, label="SDF mean [m]")
        if s.log10_variance_range is not None:
            sm = plt.cm.ScalarMappable(Normalize(*s.log10_variance_range), var_cmap)
            fig.colorbar(sm, ax=ax_v, fraction=0.046, pad=0.02, label=r"$\log_{10}\sigma^2$ [m$^2$]")
    fig.suptitle("Map snapshots: SDF mean (red: behind surface, blue: free side) and variance "
                 "(darker = smaller); grey = unknown, white = seen free; green dot = robot;\n"
                 "dots on the mean: frontier clusters (one colour each), red x: the global goal's cluster, "
                 "green squares: its viewpoints, yellow line: the tour", fontsize=11)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _topdown(rec: Recording, out: Path) -> None:
    from matplotlib.colors import ListedColormap

    from .recorder import VARIANCE_LUT

    plt = _plt()
    p = rec.points
    span = np.ptp(p.positions[:, :2], axis=0) if len(p.positions) else np.ones(2)
    aspect = float(np.clip(span[1] / max(span[0], 1e-9), 0.3, 3.0))
    fig, ax = plt.subplots(figsize=(8.5, max(3.5, 6.5 * aspect) + 1.0), constrained_layout=True)
    order = np.argsort(p.positions[:, 2], kind="stable")  # highest drawn last (seen from above)
    xy = p.positions[order, :2]
    size = max(0.5, min(8.0, 4e4 / max(len(xy), 1)))
    if p.variances is not None:
        logv = np.log10(p.variances[order])
        lo, hi = np.percentile(logv, [1.0, 99.0]) if len(logv) else (0.0, 1.0)
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=logv, s=size, cmap=ListedColormap(VARIANCE_LUT / 255.0),
                        vmin=lo, vmax=hi if hi > lo else lo + 1.0, linewidths=0)
        fig.colorbar(sc, ax=ax, shrink=0.85, label=r"$\log_{10}\sigma^2$ [m$^2$] (darker = smaller)")
    else:
        colors = p.colors[order] / 255.0 if p.colors is not None else "C0"
        ax.scatter(xy[:, 0], xy[:, 1], c=colors, s=size, linewidths=0)
    if rec.robot is not None and len(rec.robot):
        traj = rec.robot.values
        ax.plot(traj[:, 0], traj[:, 1], "-", color="#28c83c", linewidth=1.2, label="robot path")
        ax.plot(traj[-1, 0], traj[-1, 1], "o", color="#28c83c", markeredgecolor="k", label="robot")
        ax.legend(loc="upper right")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    when = _when(p.sim_time, p.step)
    ax.set_title(f"TSDF cells seen from above, coloured by variance ({when}, {len(xy)} points)")
    ax.grid(True, alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def write_report(rrd_path: str | Path, out_dir: str | Path) -> dict[str, Path]:
    """Write the figures and the summary of a run into ``out_dir``.

    Returns the written files by name: ``fig5``, ``coverage``, ``quality`` (3D runs:
    reconstruction quality logged), ``snapshots`` (2D maps logged) or ``topdown`` (3D
    TSDF points logged), ``summary_md``, ``summary_json``.
    """
    rec = read_recording(rrd_path)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VolexploreError(f"cannot create the report folder {str(out)!r}: {exc.strerror or exc}") from None
    files: dict[str, Path] = {}
    files["fig5"] = out / "fig5.png"
    _fig5(rec, files["fig5"])
    files["coverage"] = out / "coverage.png"
    _coverage(rec, files["coverage"])
    if "accuracy_m" in rec.metrics:
        files["quality"] = out / "quality.png"
        _quality(rec, files["quality"])
    if rec.snapshots:
        files["snapshots"] = out / "snapshots.png"
        _snapshots(rec, files["snapshots"])
    elif rec.points is not None and len(rec.points.positions):
        files["topdown"] = out / "topdown.png"
        _topdown(rec, files["topdown"])
    summary = summarize(rec)
    files["summary_json"] = out / "summary.json"
    files["summary_json"].write_text(json.dumps(summary, indent=2) + "\n")
    files["summary_md"] = out / "summary.md"
    files["summary_md"].write_text(_summary_md(summary, rec))
    return files


# --------------------------------------------------------------------------- viewer


def view(rrd_path: str | Path, *, wait: bool = True) -> int | subprocess.Popen:
    """Open the Rerun viewer on ``rrd_path`` (``python -m rerun_cli FILE``, the same
    rerun-sdk version that wrote it).  Returns the viewer's exit code, or the running
    process if ``wait`` is False."""
    path = Path(rrd_path)
    _check_file(path)
    try:
        proc = subprocess.Popen([sys.executable, "-m", "rerun_cli", str(path)])
    except OSError as exc:
        raise VolexploreError(f"cannot start the Rerun viewer: {exc}") from None
    return proc.wait() if wait else proc
