"""Planner comparison sweeps: every (scene, planner, seed) combination as its own task.

A sweep is planned (:func:`plan_sweep`: every combination's configuration resolved and
validated before any run starts), then run (:func:`run_sweep`) on one of two backends:

- ``"ray"``: each run is one Ray task (``num_cpus`` per task, 1 by default).  By default a
  local Ray instance sized to the machine is started (and shut down at the end); with
  ``address`` the sweep joins an existing cluster (``ray.init(address=...)``).  At most as
  many tasks are in flight as the cluster has CPUs for, so a task starts when it is
  submitted and the time limit is counted from there; a task over it is killed
  (``ray.cancel(force=True)``).
- ``"sequential"``: in this process, one run after the other, without Ray (for debugging).
  The time limit is a ``SIGALRM`` timer (``signal.setitimer``) whose handler raises
  :class:`TimeLimitExceeded` (a BaseException, so the run's own error handling lets it
  through; the runner still closes the recording).  Python handles the signal between
  bytecodes, so a run inside one long compiled kernel stops when the kernel returns; off
  the main thread no timer can be set and the limit is not enforced (a warning says so).

A run that raises, is killed or runs over the limit is recorded with ``status = "failed"``
and its ``error``; the others go on.  A run that Ctrl-C ended (sequential backend) is
recorded as failed too, and ends the sweep.  After each finished run the results are rewritten
atomically (a temporary file, then ``os.replace``) in the output folder:

- ``runs.parquet``: one row per run (:data:`RUN_SCHEMA`);
- ``progress.parquet``: one row per run and step (:data:`PROGRESS_SCHEMA`);
- ``runs/<run_id>/``: the run's ``config.json``, ``summary.json`` and recording ``run.rrd``.

The ``run_id`` is a function of (scene, planner, seed, config hash), so running the same
sweep again skips the runs already finished (``status = "ok"``) and retries failed ones.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .config import config_from_dict
from .errors import SceneError, VolexploreError
from .runner import check_writable, run_exploration, scene_config, write_json
from .scene import BUILTIN_SCENES, MAP_EXTENSIONS, MESH_EXTENSIONS, Scene

RUNS_FILE = "runs.parquet"
PROGRESS_FILE = "progress.parquet"
RUNS_DIR = "runs"
BACKENDS = ("ray", "sequential")
DEFAULT_TIME_LIMIT_S = 4 * 3600.0
INTERRUPTED = "interrupted (Ctrl-C) before the end of the run"

#: One row per run.  ``scene`` is as given on the command line; 3D runs only have
#: ``completeness`` and ``accuracy_m``; a failed run has ``status = "failed"``, its
#: ``error``, and nulls where nothing was measured.  Paths are relative to the sweep folder.
RUN_SCHEMA = pa.schema([
    ("run_id", pa.string()), ("status", pa.string()), ("error", pa.string()),
    ("scene", pa.string()), ("planner", pa.string()), ("seed", pa.int64()),
    ("code_version", pa.string()), ("config_hash", pa.string()), ("mode", pa.string()),
    ("steps", pa.int64()), ("sim_time_s", pa.float64()), ("wall_time_s", pa.float64()),
    ("path_length_m", pa.float64()), ("coverage", pa.float64()), ("completeness", pa.float64()),
    ("accuracy_m", pa.float64()), ("plan_time_median_s", pa.float64()), ("plan_time_p95_s", pa.float64()),
    ("min_clearance_m", pa.float64()), ("stop_reason", pa.string()), ("recording", pa.string()),
    ("summary", pa.string()),
])

#: One row per run and step (step 0: the start); ``completeness`` where it was measured
#: (3D, at the map rate), null elsewhere.
PROGRESS_SCHEMA = pa.schema([
    ("run_id", pa.string()), ("step", pa.int64()), ("sim_time_s", pa.float64()),
    ("path_length_m", pa.float64()), ("coverage", pa.float64()), ("entropy", pa.float64()),
    ("completeness", pa.float64()),
])


class TimeLimitExceeded(BaseException):
    """Raised in a sequential run by the time-limit timer (not an Exception: a run's own
    error handling must not swallow it)."""


@dataclass(frozen=True)
class Task:
    """One run of a sweep: everything a worker needs, nothing it must look up."""

    run_id: str
    scene: str  #: as given (a builtin name or a scene file)
    planner: str  #: ``[planner] kind``
    seed: int
    config: dict  #: the fully resolved configuration (``Config.to_dict()``)
    config_hash: str
    code_version: str
    record: bool = True  #: write the run's recording (.rrd)


@dataclass
class TaskResult:
    """What a task returns: its row of ``runs.parquet`` and its rows of ``progress.parquet``."""

    row: dict
    progress: list[dict] = field(default_factory=list)


@dataclass
class SweepReport:
    """What :func:`run_sweep` did."""

    ran: int  #: runs executed now
    skipped: int  #: runs already finished in the folder (resume)
    failed: int  #: runs executed now that failed
    rows: list[dict]  #: every row of runs.parquet after the sweep


# ------------------------------------------------------------------ inputs

def parse_names(text: str, what: str) -> list[str]:
    """A comma-separated list (``"intel,hallway"``), duplicates dropped, order kept."""
    names = list(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise VolexploreError(f"{what}: no names given in {text!r}")
    return names


def parse_seeds(text: str) -> list[int]:
    """Seeds as ``0-4`` (inclusive), ``0,2,5`` or a mix (``0-2,7``)."""
    seeds: list[int] = []
    for item in (t.strip() for t in str(text).split(",")):
        single, span = re.fullmatch(r"\d+", item), re.fullmatch(r"(\d+)-(\d+)", item)
        if single:
            seeds.append(int(item))
        elif span and int(span[1]) <= int(span[2]):
            seeds.extend(range(int(span[1]), int(span[2]) + 1))
        else:
            raise VolexploreError(f"seeds: bad item {item!r} in {text!r} (write a range 0-4 or a list 0,2,5 "
                             "of integers >= 0)")
    return list(dict.fromkeys(seeds))


def check_scene(source: str) -> None:
    """A builtin scene name, or an existing mesh or ROS map file (checked before any run)."""
    if source in BUILTIN_SCENES:
        return
    path = Path(source)
    if path.suffix.lower() in MESH_EXTENSIONS + MAP_EXTENSIONS and path.is_file():
        return
    raise SceneError(f"unknown scene {source!r}: not a builtin scene ({', '.join(BUILTIN_SCENES)}) nor an "
                     f"existing mesh ({', '.join(MESH_EXTENSIONS)}) or ROS map (.yaml) file")


def code_version() -> str:
    """The package version, with the git description of its checkout when there is one
    (``0.1.0+g<describe>``); never fails for want of git."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=10)
        described = out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        described = ""
    return f"{__version__}+g{described}" if described else __version__


def config_hash(config: dict) -> str:
    """A hash of a fully resolved configuration dict (its sorted JSON)."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def make_run_id(scene: str, planner: str, seed: int, chash: str) -> str:
    """A readable, deterministic id: ``<scene>-<planner>-s<seed>-<hash of all four>``."""
    digest = hashlib.sha256(json.dumps([scene, planner, seed, chash]).encode()).hexdigest()[:10]
    stem = re.sub(r"[^A-Za-z0-9_.]+", "_", Path(scene).stem) or "scene"
    return f"{stem}-{planner}-s{seed}-{digest}"


def plan_sweep(scenes: list[str], planners: list[str], seeds: list[int], *, steps: int | None = None,
               config_file: Path | None = None, record: bool = True) -> list[Task]:
    """Every combination's task, its configuration resolved (the scene's own explore.toml,
    then ``config_file``, then seed, planner kind and step budget) and validated as a file's
    values are; any bad input fails here, before any run starts."""
    # Inputs: scenes and seeds named and known (a planner kind is checked by the configuration
    # it goes into, below, as a file's would be).
    for scene in scenes:
        check_scene(scene)
    if not seeds:
        raise VolexploreError("seeds: none given")
    # One resolved configuration per combination.
    version = code_version()
    tasks = []
    for scene in scenes:
        base = scene_config(scene, config_file)
        for planner in planners:
            for seed in seeds:
                data: dict = {"seed": seed, "planner": {"kind": planner}}
                if steps is not None:
                    data["explore"] = {"max_steps": steps}
                resolved = config_from_dict(data, base=base).to_dict()
                chash = config_hash(resolved)
                tasks.append(Task(make_run_id(scene, planner, seed, chash), scene, planner, seed, resolved, chash,
                                  version, record))
    return tasks


# ------------------------------------------------------------------ one run

def _num(value) -> float | None:
    """A finite float, or None (null) for what was not measured."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _base_row(task: Task) -> dict:
    """A row of every column, null but for what the task itself says."""
    return {**dict.fromkeys(RUN_SCHEMA.names), "run_id": task.run_id, "scene": task.scene, "planner": task.planner, "seed": task.seed,
            "code_version": task.code_version, "config_hash": task.config_hash}


def failed_result(task: Task, error: str, wall_time_s: float | None = None,
                  stop_reason: str = "failed") -> TaskResult:
    """The row of a run that raised, was killed or ran over its time limit."""
    return TaskResult({**_base_row(task), "status": "failed", "error": error, "wall_time_s": _num(wall_time_s),
                       "stop_reason": stop_reason})


def time_limit_message(limit_s: float) -> str:
    return f"time limit of {limit_s:g} s exceeded"


def run_task(task: Task, out: str) -> TaskResult:
    """Run one task, writing its files under ``out``/runs/<run_id>/; any exception is
    caught and returned as a failed row (a time limit's :class:`TimeLimitExceeded` is not)."""
    t0 = time.perf_counter()
    run_dir = Path(out) / RUNS_DIR / task.run_id
    recording = run_dir / "run.rrd" if task.record else None
    try:
        # The world and the configuration, rebuilt from the task's data.
        scene = Scene.load(task.scene)
        config = config_from_dict(task.config)
        write_json(run_dir / "config.json", {"scene": task.scene, "planner": task.planner, "seed": task.seed,
                                             "config_hash": task.config_hash, "config": task.config})
        # The run, its summary written next to its recording.
        summary = run_exploration(scene, config, scene_label=task.scene, record=recording,
                                  summary=run_dir / "summary.json", progress=False)
    except Exception as exc:  # noqa: BLE001 - one run's failure is recorded and must not stop the sweep
        return failed_result(task, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
    return result_from_summary(task, summary, recording=recording, out=Path(out))


def result_from_summary(task: Task, summary: dict, *, recording: Path | None, out: Path) -> TaskResult:
    """The rows of a finished run, from the runner's summary dict."""
    plan = np.asarray(summary["plan_time_s"], dtype=np.float64)
    rel = (lambda p: str(Path(p).relative_to(out)) if p is not None else None)
    # An interrupted run (Ctrl-C in the sequential backend) is kept but counts as failed: resume reruns it.
    interrupted = summary["stop_reason"] == "interrupted"
    row = {**_base_row(task), "status": "failed" if interrupted else "ok",
           "error": INTERRUPTED if interrupted else None, "mode": summary["mode"], "steps": int(summary["steps"]),
           "sim_time_s": _num(summary["sim_time_s"]), "wall_time_s": _num(summary["wall_time_s"]),
           "path_length_m": _num(summary["path_length_m"]), "coverage": _num(summary["coverage"]),
           "completeness": _num(summary.get("completeness")), "accuracy_m": _num(summary.get("accuracy_m")),
           "plan_time_median_s": _num(np.median(plan)) if plan.size else None,
           "plan_time_p95_s": _num(np.percentile(plan, 95)) if plan.size else None,
           "min_clearance_m": _num(summary["min_clearance_m"]), "stop_reason": summary["stop_reason"],
           "recording": rel(recording), "summary": rel(out / RUNS_DIR / task.run_id / "summary.json")}
    completeness = {q["step"]: q["completeness"] for q in summary.get("quality", [])}
    progress = [{"run_id": task.run_id, "step": step, "sim_time_s": _num(t), "path_length_m": _num(length),
                 "coverage": _num(cov), "entropy": _num(h), "completeness": _num(completeness.get(step))}
                for step, (t, length, cov, h) in enumerate(zip(summary["sim_time_per_step"],
                                                               summary["path_length_per_step"],
                                                               summary["coverage_per_step"], summary["entropy"]))]
    return TaskResult(row, progress)


# ------------------------------------------------------------------ results

def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def read_table(path: Path) -> list[dict]:
    """The rows of a results file (none if it does not exist)."""
    if not Path(path).is_file():
        return []
    return pq.read_table(path).to_pylist()


class ResultStore:
    """``runs.parquet`` and ``progress.parquet`` of a sweep folder; a run added replaces
    an earlier row of the same ``run_id`` (a retried failure), and both files are
    rewritten atomically after each run, so an interrupted sweep keeps what was done."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.runs = {r["run_id"]: r for r in read_table(self.out / RUNS_FILE)}
        self.progress: dict[str, list[dict]] = {}
        for r in read_table(self.out / PROGRESS_FILE):
            self.progress.setdefault(r["run_id"], []).append(r)

    def finished(self) -> set[str]:
        """The run_ids already done (status ok)."""
        return {k for k, r in self.runs.items() if r.get("status") == "ok"}

    def add(self, result: TaskResult) -> None:
        run_id = result.row["run_id"]
        self.runs[run_id] = result.row
        self.progress[run_id] = result.progress
        self.write()

    def write(self) -> None:
        _write_atomic(pa.Table.from_pylist(list(self.runs.values()), schema=RUN_SCHEMA), self.out / RUNS_FILE)
        rows = [r for rows in self.progress.values() for r in rows]
        _write_atomic(pa.Table.from_pylist(rows, schema=PROGRESS_SCHEMA), self.out / PROGRESS_FILE)


# ------------------------------------------------------------------ backends

def run_sweep(tasks: list[Task], out: Path, *, workers: str = "ray", address: str | None = None,
              time_limit_s: float = DEFAULT_TIME_LIMIT_S, cpus_per_task: float = 1.0,
              progress: bool = True) -> SweepReport:
    """Run the tasks not yet finished in ``out`` on the ``workers`` backend ("ray" or
    "sequential"), recording each result as it comes; returns what was done."""
    from tqdm import tqdm

    if workers not in BACKENDS:
        raise VolexploreError(f"workers: unknown backend {workers!r} (known: {', '.join(BACKENDS)})")
    if not time_limit_s > 0:
        raise VolexploreError(f"time limit must be > 0 s, got {time_limit_s!r}")
    out = Path(out)
    check_writable(out / RUNS_FILE, "sweep results file")
    # Resume: the runs finished in an earlier sweep into this folder are skipped.
    store = ResultStore(out)
    done = store.finished()
    todo = [t for t in tasks if t.run_id not in done]
    failed = 0
    bar = tqdm(total=len(todo), desc="sweep", unit="run", disable=not progress, file=sys.stderr)
    if progress and len(todo) < len(tasks):
        bar.write(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} runs already finished in {out}")

    def finish(result: TaskResult) -> None:
        nonlocal failed
        failed += result.row["status"] != "ok"
        store.add(result)
        bar.update(1)
        bar.set_postfix(failed=failed)

    # Run: every remaining task on the chosen backend.
    try:
        if workers == "sequential":
            run_sequential(todo, out, time_limit_s, finish)
        else:
            run_ray(todo, out, time_limit_s, finish, address=address, cpus_per_task=cpus_per_task)
    finally:
        bar.close()
    return SweepReport(ran=len(todo), skipped=len(tasks) - len(todo), failed=failed, rows=list(store.runs.values()))


def run_sequential(tasks: list[Task], out: Path, time_limit_s: float, finish) -> None:
    """One task after the other in this process; the time limit by ``SIGALRM``."""
    timed = threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
    if not timed:
        warnings.warn("the sequential backend enforces the time limit only on the main thread", stacklevel=2)

    def on_alarm(signum, frame):
        raise TimeLimitExceeded

    for task in tasks:
        t0 = time.perf_counter()
        previous = signal.signal(signal.SIGALRM, on_alarm) if timed else None
        try:
            if timed:
                signal.setitimer(signal.ITIMER_REAL, time_limit_s)
            result = run_task(task, str(out))
        except TimeLimitExceeded:
            result = failed_result(task, time_limit_message(time_limit_s), time.perf_counter() - t0,
                                   stop_reason="time limit exceeded")
        finally:
            if timed:
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, previous)
        finish(result)
        if result.row["error"] == INTERRUPTED:  # Ctrl-C ended the run: it ends the sweep too
            raise KeyboardInterrupt


def run_ray(tasks: list[Task], out: Path, time_limit_s: float, finish, *, address: str | None = None,
            cpus_per_task: float = 1.0) -> None:
    """Each task as a Ray task; an initialised Ray session is used as it is, else a local
    instance sized to the machine is started (or the cluster at ``address`` joined)."""
    import ray

    started = not ray.is_initialized()
    if started and address:
        ray.init(address=address, log_to_driver=False)
    elif started:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=cpus_per_task, max_retries=0)(run_task)
        # In flight: no more tasks than the cluster runs at once, so each starts when submitted.
        window = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus_per_task))
        queue, pending = list(tasks), {}
        while queue or pending:
            while queue and len(pending) < window:
                task = queue.pop(0)
                pending[remote.remote(task, str(out))] = (task, time.monotonic())
            wait = min(1.0, max(0.0, min(t0 + time_limit_s for _, t0 in pending.values()) - time.monotonic()))
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=wait)
            # Finished: its result, or the error of a task that died (worker crash, cancel).
            for ref in ready:
                task, t0 = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    result = failed_result(task, f"{type(exc).__name__}: {exc}", time.monotonic() - t0)
                finish(result)
            # Over the time limit: killed, recorded as failed.
            now = time.monotonic()
            for ref, (task, t0) in list(pending.items()):
                if now - t0 > time_limit_s:
                    ray.cancel(ref, force=True)
                    del pending[ref]
                    finish(failed_result(task, time_limit_message(time_limit_s), now - t0,
                                         stop_reason="time limit exceeded"))
    finally:
        if started:
            ray.shutdown()
