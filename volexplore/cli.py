"""Command line: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import VolexploreError


def cmd_map(args: argparse.Namespace) -> int:
    """Map a scene along a scripted trajectory and report reconstruction accuracy."""
    from .config import Config, config_from_dict, load_config
    from .mapping import map_views, scripted_views
    from .runner import check_writable, write_mesh, write_outputs
    from .scene import Scene
    from .sensors import build_sensor
    from .sequence_cli import cmd_map_sequence, reject_sequence_flags
    from .tsdf import build_tsdf, map_file_path

    if Path(args.scene).is_dir():  # a user's posed depth sequence
        return cmd_map_sequence(args)
    reject_sequence_flags(args)
    config = load_config(args.config) if args.config else Config()
    config = config_from_dict(overrides(args), base=config)  # validated as a file's values are
    for path, what in ((args.save_mesh, "mesh file"), (args.save_map, "map file"), (args.summary, "summary file")):
        check_writable(path, what)
    scene = Scene.load(args.scene)
    camera = build_sensor(config.sensor, planar=False)
    if not hasattr(camera, "fx"):
        raise VolexploreError("volexplore map needs sensor.kind = 'camera'")
    tsdf = build_tsdf(config)
    poses = scripted_views(scene, args.views, clearance=config.robot.radius + config.robot.safety_margin,
                           seed=config.seed)
    t0 = time.perf_counter()
    result = map_views(scene, camera, poses, tsdf, np.random.default_rng(config.seed))
    summary = {"scene": args.scene, "seed": config.seed, **result.summary(),
               "wall_time_s": time.perf_counter() - t0}
    print(f"mapped {len(poses)} views of {args.scene} at {tsdf.voxel_size * 100:.0f} cm voxels "
          f"(trunc {tsdf.trunc_pos:g} m / {tsdf.trunc_neg:g} m)")
    rows = [("Gaussian TSDF", result.quality)] + [
        (f"Open3D native, weight >= {w:g}", q) for w, q in result.native_quality.items()]
    thresholds = list(result.quality.completeness_at)
    print(f"  {'map':<30} {'accuracy':>9}  completeness within " + "  ".join(f"{t * 100:g} cm" for t in thresholds))
    for name, q in rows:
        cells = "  ".join(f"{q.completeness_at[t] * 100:5.1f}%".rjust(len(f"{t * 100:g} cm")) for t in thresholds)
        print(f"  {name:<30} {q.accuracy_m * 1000:6.2f} mm  {' ' * len('completeness within ')}{cells}")
    print(f"  map: {tsdf.num_tsdf_cells} TSDF cells, {tsdf.num_seen_cells} seen cells, {tsdf.num_blocks} blocks")
    outputs = []
    if args.save_mesh:
        summary["mesh_file"] = str(args.save_mesh)
        outputs.append(("mesh file", args.save_mesh, lambda: write_mesh(args.save_mesh, result.mesh)))
    if args.save_map:
        summary["map_file"] = str(map_file_path(args.save_map))
        outputs.append(("map file", args.save_map, lambda: tsdf.save(args.save_map)))
    errors = write_outputs(summary, args.summary, outputs)
    for what, path in (("summary", args.summary), ("mesh", args.save_mesh), ("map", summary.get("map_file"))):
        if path and str(path) not in errors:
            print(f"  {what} written to {path}")
    return 1 if errors else 0


def overrides(args: argparse.Namespace) -> dict:
    """The command line's configuration overrides, as the tables of a config file:
    ``--seed`` is ``seed``, ``--steps`` is ``explore.max_steps``."""
    data: dict = {}
    if getattr(args, "seed", None) is not None:
        data["seed"] = args.seed
    if getattr(args, "steps", None) is not None:
        data["explore"] = {"max_steps": args.steps}
    return data


def _parse_start(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise VolexploreError(f"--start must be X,Y[,Z[,YAW]] (numbers), got {text!r}") from None
    if not 2 <= len(vals) <= 4:
        raise VolexploreError(f"--start must be X,Y[,Z[,YAW]], got {text!r}")
    return vals


def cmd_explore(args: argparse.Namespace) -> int:
    """Explore a scene autonomously and record the run."""
    from .config import config_from_dict
    from .runner import run_exploration, scene_config
    from .scene import Scene

    config = config_from_dict(overrides(args), base=scene_config(args.scene, args.config))  # validated as a file is
    scene = Scene.load(args.scene)
    record = args.record or Path(f"{Path(args.scene).stem}-seed{config.seed}.rrd")
    summary = run_exploration(scene, config, scene_label=args.scene, start=_parse_start(args.start),
                              record=record, summary=args.summary, save_map=args.save_map,
                              save_mesh=args.save_mesh, progress=not args.quiet)
    print(f"{args.scene}: {summary['steps']} steps, {summary['sim_time_s']:.0f} s simulated, "
          f"{summary['path_length_m']:.1f} m, coverage {summary['coverage'] * 100:.1f}%, "
          f"median plan {1000 * float(np.median(summary['plan_time_s'] or [0])):.1f} ms; "
          f"stopped: {summary['stop_reason']}")
    if "accuracy_m" in summary:  # 3D: the reconstruction against the observable ground truth
        within = "  ".join(f"{k[len('completeness_'):]} {v * 100:.1f}%" for k, v in summary.items()
                           if k.startswith("completeness_"))
        print(f"  surface: accuracy {summary['accuracy_m'] * 1000:.2f} mm; completeness within {within}")
    return 1 if summary.get("output_errors") else 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """The paper's three 2D experiments (Sec. VI)."""
    from .reproduce import reproduce

    reproduce(args.out, paper=args.paper, steps=args.steps, progress=not args.quiet)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Every combination of scenes, planners and seeds as its own task (Ray or in-process)."""
    from .sweep import parse_names, parse_seeds, plan_sweep, run_sweep

    tasks = plan_sweep(parse_names(args.scenes, "scenes"), parse_names(args.planners, "planners"),
                       parse_seeds(args.seeds), steps=args.steps, config_file=args.config, record=not args.no_record)
    report = run_sweep(tasks, args.out, workers=args.workers, address=args.address, time_limit_s=args.time_limit,
                       cpus_per_task=args.cpus_per_task, progress=not args.quiet)
    print(f"sweep: {report.ran} runs done ({report.failed} failed), {report.skipped} already finished; "
          f"results in {args.out}")
    return 1 if report.failed else 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Figures and a table comparing the planners of a sweep."""
    from .compare import write_comparison

    for name, path in write_comparison(args.folder, args.out or args.folder / "compare").items():
        print(f"{name}: {path}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report

    out = args.out or args.recording.with_suffix("")
    files = write_report(args.recording, out)
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from .report import view

    view(args.recording)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .scene import BUILTIN_SCENES
    from .sequence_cli import add_sequence_arguments

    parser = argparse.ArgumentParser(prog="volexplore", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("map", help="map a scene along a scripted trajectory and print the accuracy, "
                                   "or fuse a posed depth sequence (a folder)")
    p.add_argument("scene", help=f"builtin name ({', '.join(BUILTIN_SCENES)}), mesh file or ROS map .yaml; "
                                 "or a sequence folder (Open3D's depth/*.png + .log, or TUM RGB-D)")
    p.add_argument("--views", type=int, default=24, help="number of depth views (default 24)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the config's, 0)")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration")
    p.add_argument("--save-mesh", type=Path, default=None, help="write the reconstructed mesh (.ply)")
    p.add_argument("--save-map", type=Path, default=None, help="write the map (.npz, GaussianTSDF.load reads it)")
    p.add_argument("--summary", type=Path, default=None, help="write a JSON summary")
    add_sequence_arguments(p)
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("explore", help="explore a scene autonomously, recording the run to .rrd")
    p.add_argument("scene", help=f"builtin name ({', '.join(BUILTIN_SCENES)}), mesh file (3D) or ROS map .yaml (2D)")
    p.add_argument("--steps", type=int, default=None, help="planning step budget")
    p.add_argument("--seed", type=int, default=None, help="seed of the sensor noise (default: the config's, 0)")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration (unknown keys are errors)")
    p.add_argument("--start", default=None, help="start pose X,Y[,Z[,YAW]] (default: derived from the scene)")
    p.add_argument("--record", type=Path, default=None, help="recording to write (default: SCENE-seedS.rrd)")
    p.add_argument("--summary", type=Path, default=None, help="write a JSON summary")
    p.add_argument("--save-map", type=Path, default=None, help="write the final map (.npz)")
    p.add_argument("--save-mesh", type=Path, default=None, help="write the final mesh (.ply)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_explore)

    p = sub.add_parser("reproduce", help="the paper's three 2D experiments (Sec. VI), with figures")
    p.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default ./reproduction)")
    p.add_argument("--paper", action="store_true", help="the paper's literal settings (sigma0 = 0.001)")
    p.add_argument("--steps", type=int, default=None, help="override the step budget of each run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("sweep", help="explore every combination of scenes, planners and seeds (on Ray), "
                                     "into runs.parquet and progress.parquet")
    p.add_argument("--scenes", required=True, help="comma-separated scenes (builtin names or scene files)")
    p.add_argument("--planners", default="mi_tree", help="comma-separated [planner] kinds (default mi_tree)")
    p.add_argument("--seeds", default="0", help="seeds: a range 0-4 or a list 0,2,5 (default 0)")
    p.add_argument("--out", type=Path, required=True, help="results folder (a second run resumes in it)")
    p.add_argument("--steps", type=int, default=None, help="override the step budget of each run")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration over each scene's own")
    p.add_argument("--workers", choices=("ray", "sequential"), default="ray",
                   help="ray (default: a local instance, or --address) or sequential (in-process, no Ray)")
    p.add_argument("--address", default=None, help="join the Ray cluster at this address (e.g. auto, ray://host:10001)")
    p.add_argument("--time-limit", type=float, default=4 * 3600.0, help="per-run wall-clock limit, s (default 4 h)")
    p.add_argument("--cpus-per-task", type=float, default=1.0, help="Ray CPUs reserved per run (default 1)")
    p.add_argument("--no-record", action="store_true", help="write no recording (.rrd) per run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("compare", help="figures and a Markdown table comparing the planners of a sweep")
    p.add_argument("folder", type=Path, help="a sweep's results folder")
    p.add_argument("--out", type=Path, default=None, help="figure folder (default FOLDER/compare)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("report", help="figures and a summary from a recording (offline, no viewer)")
    p.add_argument("recording", type=Path)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: next to the recording)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("view", help="open a recording in the Rerun viewer")
    p.add_argument("recording", type=Path)
    p.set_defaults(func=cmd_view)
    return parser


#: the commands that run the numba kernels (the others read results)
COMPILING = ("map", "explore", "reproduce", "sweep")


def note_first_compilation() -> None:
    """Say on stderr, before a command starts, when its first steps will compile the
    numba kernels (an empty cache: a fresh install, or a kernel changed since)."""
    from .kernels import TOP_LEVEL, uncached_kernels

    missing = uncached_kernels()
    if missing:
        print(f"volexplore: {len(missing)} of {len(TOP_LEVEL)} numba kernels are not in their cache yet: the first "
              "steps compile them (one to two minutes on 2 cores, once; tools/warmup.py does it ahead)",
              file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command in COMPILING:
            note_first_compilation()
        return args.func(args)
    except VolexploreError as exc:
        print(f"volexplore: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("volexplore: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
