"""``volexplore map DIR``: the flags and the command over :mod:`volexplore.sequence`
(kept free of heavy imports, since the argument parser is built for every command)."""

from __future__ import annotations

import math
from pathlib import Path

from .errors import InputError

#: Open3D's ``PinholeCameraIntrinsicParameters.PrimeSenseDefault`` (640 x 480), Open3D's pixel convention.
PRIMESENSE = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5}


#: ``--noise constant``: the standard deviation (m) when none is given (``constant:SIGMA``).
CONSTANT_NOISE = 0.01


def _parse_noise(text: str) -> tuple[float, str]:
    """``--noise``: the eq. 23 coefficient, or ``constant[:SIGMA]`` (metres at every depth)."""
    word, _, rest = text.strip().lower().partition(":")
    model = "constant" if word == "constant" else "kinect"
    number = (rest or str(CONSTANT_NOISE)) if model == "constant" else text
    try:
        value = float(number)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--noise must be the eq. 23 coefficient or constant[:SIGMA] (numbers > 0), got {text!r}")
    return value, model


SEQUENCE_FLAGS = ("intrinsic", "fx", "fy", "cx", "cy", "depth_scale", "depth_min", "depth_max", "voxel_size",
                  "trunc_pos", "trunc_neg", "noise", "every", "record")


def add_sequence_arguments(p) -> None:
    """The ``volexplore map DIR`` flags (argparse); all default to None (= the documented default)."""
    g = p.add_argument_group("a posed depth sequence (SCENE is a folder)")
    g.add_argument("--intrinsic", type=Path, default=None, help="Open3D PinholeCameraIntrinsic JSON")
    for name, default in PRIMESENSE.items():
        g.add_argument(f"--{name}", type=float, default=None, help=f"intrinsic {name} (default {default})")
    g.add_argument("--depth-scale", type=float, default=None,
                   help="depth units per metre (default 1000 for Open3D's layout, 5000 for TUM)")
    g.add_argument("--depth-min", type=float, default=None, help="minimum range in metres (default 0)")
    g.add_argument("--depth-max", type=float, default=None, help="maximum range in metres (default 3)")
    g.add_argument("--voxel-size", type=float, default=None, help="voxel edge in metres (default 0.02)")
    g.add_argument("--trunc-pos", type=float, default=None, help="positive truncation in metres (default 4 voxels)")
    g.add_argument("--trunc-neg", type=float, default=None, help="negative truncation in metres (default 2 voxels)")
    g.add_argument("--noise", default=None, help="eq. 23 depth noise coefficient (default 1.425e-3), or "
                   f"constant[:SIGMA] (a constant standard deviation, default {CONSTANT_NOISE} m)")
    g.add_argument("--every", type=int, default=None, help="fuse every N-th frame (default 1)")
    g.add_argument("--record", type=Path, default=None, help="write a Rerun recording (.rrd) of the fusion")
    g.add_argument("--quiet", action="store_true", help="no progress bar")


def reject_sequence_flags(args) -> None:
    """Sequence flags make no sense with a built-in scene: say so rather than ignore them."""
    given = [f"--{name.replace('_', '-')}" for name in SEQUENCE_FLAGS if getattr(args, name, None) is not None]
    if given:
        raise InputError(f"{', '.join(given)} apply only when SCENE is a sequence folder; {args.scene} is not one")


def cmd_map_sequence(args) -> int:
    """``volexplore map DIR``: fuse a posed depth sequence, print and write the outputs."""
    import numpy as np

    from .open3d_interface import check_intrinsic
    from .recorder import Recorder
    from .runner import check_writable, write_outputs
    from .sequence import map_sequence, read_intrinsic
    from .tsdf import GaussianTSDF, map_file_path, write_variance_ply

    root = Path(args.scene)
    for flag, value, default in (("--views", args.views, 24), ("--seed", args.seed, None),
                                 ("--config", args.config, None)):
        if value != default:
            raise InputError(f"{flag} applies to scenes, not to the sequence folder {root}")
    flags = [n for n in PRIMESENSE if getattr(args, n) is not None]
    if args.intrinsic is not None:
        if flags:
            raise InputError(f"give --intrinsic or --{'/--'.join(PRIMESENSE)}, not both")
        K, width, height = read_intrinsic(args.intrinsic)
        size, source = (width, height), f"the intrinsics of {args.intrinsic}"
    else:
        vals = {n: PRIMESENSE[n] if getattr(args, n) is None else getattr(args, n) for n in PRIMESENSE}
        K = check_intrinsic(np.array([[vals["fx"], 0, vals["cx"]], [0, vals["fy"], vals["cy"]], [0, 0, 1.0]]),
                            "--fx/--fy/--cx/--cy")
        size = None
        source = "the intrinsics " + ("given" if flags else "(PrimeSense defaults)") + \
            f" fx={vals['fx']:g} fy={vals['fy']:g} cx={vals['cx']:g} cy={vals['cy']:g}"
    every = 1 if args.every is None else args.every
    if every < 1:
        raise InputError(f"--every must be >= 1, got {every}")
    voxel = 0.02 if args.voxel_size is None else args.voxel_size
    depth_max = 3.0 if args.depth_max is None else args.depth_max
    for path, what in ((args.save_mesh, "mesh file"), (args.save_map, "map file"), (args.summary, "summary file"),
                       (args.record, "recording")):
        check_writable(path, what)
    noise_coeff, noise_model = (1.425e-3, "kinect") if args.noise is None else _parse_noise(args.noise)
    noise = {"noise_coeff": noise_coeff, "noise_model": noise_model}
    tsdf = GaussianTSDF(voxel, trunc_pos=4 * voxel if args.trunc_pos is None else args.trunc_pos,
                        trunc_neg=args.trunc_neg, depth_min=0.0 if args.depth_min is None else args.depth_min,
                        **noise)
    recorder = None
    if args.record is not None:
        recorder = Recorder(args.record, config={"command": "map", "sequence": str(root), **tsdf.config(),
                                                 "depth_max": depth_max, "every": every}, recording_name=root.name,
                            two_d=False)
    try:
        summary = map_sequence(root, K=K, size=size, intrinsic_source=source, tsdf=tsdf,
                               depth_scale=args.depth_scale, depth_max=depth_max, every=every, recorder=recorder,
                               progress=not args.quiet)
    finally:
        if recorder is not None:
            recorder.close()
    mesh = summary.pop("_mesh")
    for note in summary["notes"]:
        print(f"note: {note}")
    print(f"fused {summary['fused']} of {summary['frames']} frames of {root} ({summary['layout']} layout) at "
          f"{voxel * 100:g} cm voxels in {summary['wall_time_s']:.1f} s "
          f"({summary['integrate_ms_per_frame']:.1f} ms per frame to integrate)")
    print(f"  map: {summary['tsdf_cells']} TSDF cells, {summary['seen_cells']} seen cells, {summary['blocks']} "
          f"blocks ({summary['memory_bytes'] / 1e6:.1f} MB), entropy {summary['entropy']:.0f} nats")
    pct = summary["vertex_std_mm_percentiles_5_50_95"]
    print(f"  mesh: {summary['mesh_vertices']} vertices, {summary['mesh_triangles']} triangles"
          + (f"; vertex standard deviation {pct[1]:.2f} mm median ({pct[0]:.2f}-{pct[2]:.2f} mm, 5-95%)"
             if pct else ""))
    # As the other commands do: the summary first, then each output on its own (one failing
    # does not lose the others; the exit status is then 1).
    outputs = []
    if args.save_mesh:
        summary["mesh_file"] = str(args.save_mesh)
        outputs.append(("mesh file", args.save_mesh, lambda: write_variance_ply(args.save_mesh, mesh)))
    if args.save_map:
        summary["map_file"] = str(map_file_path(args.save_map))
        outputs.append(("map file", args.save_map, lambda: tsdf.save(args.save_map)))
    errors = write_outputs(summary, args.summary, outputs)
    for what, path in (("summary", args.summary), ("mesh (colour and scalar: variance)", args.save_mesh),
                       ("map", summary.get("map_file"))):
        if path and str(path) not in errors:
            print(f"  {what} written to {path}")
    if recorder is not None and recorder.enabled:
        print(f"  recording written to {args.record}")
    return 1 if errors else 0
