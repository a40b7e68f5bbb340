"""Command line: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import VolexploreError


def _write_json(path: Path, data: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2) + "\n")
    except OSError as exc:
        raise VolexploreError(f"cannot write {path}: {exc.strerror or exc}") from exc


def _check_writable(path: Path | None, what: str) -> None:
    """Fail before a long run, not after it, when an output cannot be written."""
    if path is None:
        return
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VolexploreError(f"cannot create the folder of {what} {path}: {exc.strerror or exc}") from exc
    probe = parent / f".volexplore-write-test-{path.name}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise VolexploreError(f"{what} {path} is not writable: {exc.strerror or exc}") from exc


def cmd_map(args: argparse.Namespace) -> int:
    """Map a scene along a scripted trajectory and report reconstruction accuracy."""
    import open3d as o3d

    from .config import Config, build_tsdf, load_config
    from .mapping import map_views, scripted_views
    from .scene import Scene

    config = load_config(args.config) if args.config else Config()
    if args.seed is not None:
        config.seed = args.seed
    for path, what in ((args.save_mesh, "mesh file"), (args.save_map, "map file"), (args.summary, "summary file")):
        _check_writable(path, what)
    scene = Scene.load(args.scene)
    camera = config.sensor.build()
    if not hasattr(camera, "fx"):
        raise VolexploreError("volexplore map needs sensor.kind = 'camera'")
    tsdf = build_tsdf(config)
    poses = scripted_views(scene, args.views, clearance=config.robot.radius + config.robot.safety_margin)
    t0 = time.perf_counter()
    result = map_views(scene, camera, poses, tsdf, np.random.default_rng(config.seed))
    summary = {"scene": args.scene, "seed": config.seed, **result.summary(),
               "wall_time_s": time.perf_counter() - t0}
    g, n = result.quality, result.native_quality
    print(f"mapped {len(poses)} views of {args.scene} at {tsdf.voxel_size * 100:.0f} cm voxels")
    print(f"  Gaussian TSDF:  accuracy {g.accuracy_m * 1000:.2f} mm ({g.accuracy_m / tsdf.voxel_size:.3f} voxel), "
          f"completeness {g.completeness * 100:.1f}% within {g.threshold_m * 100:.0f} cm")
    print(f"  Open3D native:  accuracy {n.accuracy_m * 1000:.2f} mm ({n.accuracy_m / tsdf.voxel_size:.3f} voxel), "
          f"completeness {n.completeness * 100:.1f}% within {n.threshold_m * 100:.0f} cm")
    print(f"  map: {tsdf.num_tsdf_cells} TSDF cells, {tsdf.num_seen_cells} seen cells, {tsdf.num_blocks} blocks")
    if args.save_mesh:
        if not o3d.io.write_triangle_mesh(str(args.save_mesh), result.mesh):
            raise VolexploreError(f"cannot write mesh file {args.save_mesh}")
        print(f"  mesh written to {args.save_mesh}")
    if args.save_map:
        print(f"  map written to {tsdf.save(args.save_map)}")
    if args.summary:
        _write_json(args.summary, summary)
        print(f"  summary written to {args.summary}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="volexplore", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("map", help="map a scene along a scripted trajectory and print the accuracy")
    p.add_argument("scene", help="builtin name (office, intel, circles, hallway), mesh file or ROS map .yaml")
    p.add_argument("--views", type=int, default=24, help="number of depth views (default 24)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the config's, 0)")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration")
    p.add_argument("--save-mesh", type=Path, default=None, help="write the reconstructed mesh (.ply)")
    p.add_argument("--save-map", type=Path, default=None, help="write the map (.npz, GaussianTSDF.load reads it)")
    p.add_argument("--summary", type=Path, default=None, help="write a JSON summary")
    p.set_defaults(func=cmd_map)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except VolexploreError as exc:
        print(f"volexplore: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("volexplore: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
