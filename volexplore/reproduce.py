"""The paper's 2D reproduction (Sec. VI): random circles, hallway with dead ends,
Intel Research Lab, each explored with a single depth row, Kinect noise (eq. 23),
differential-drive (v, omega) primitives and asymmetric truncation.

``paper=True`` uses the paper's literal pseudo-prior sigma_0 = 0.001 (Sec. VI);
the default uses the value that reaches the coverage target (see the README for
the measurements of both).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .config import Config, config_from_dict, load_config
from .report import write_report
from .runner import run_exploration, write_json
from .scene import SCENES_DIR, Scene

ENVIRONMENTS = ("circles", "hallway", "intel")

#: What the paper shows for each environment (Figs. 2-4): the last snapshot time, s.
PAPER_TIMES = {"circles": None, "hallway": 391.0, "intel": 1478.0}

PAPER_SIGMA0 = 0.001


#: The reproduction's own settings over each environment's ``explore.toml``: the paper's
#: planner alone (no global layer, so that the reproduction shows what the paper's method
#: does by itself, and it ends at its budget), and step budgets that reach past the paper's
#: last snapshots; circles and hallway drive forward only, as in the paper's figures (the
#: Intel map needs reversing to back out of the tight spots it drives into).
REPRODUCTION = {
    "circles": {"motion": {"speeds": [0.0, 0.5]}, "explore": {"max_steps": 400}},
    "hallway": {"motion": {"speeds": [0.0, 0.5]}, "explore": {"max_steps": 500}},
    "intel": {"explore": {"max_steps": 3500}},
}


def environment_config(name: str, paper: bool = False) -> Config:
    """The run configuration of one environment: its ``scenes/NAME/explore.toml`` and the
    reproduction's settings (:data:`REPRODUCTION`)."""
    path = SCENES_DIR / name / "explore.toml"
    config = load_config(path) if path.is_file() else Config()
    config = config_from_dict({"frontier": {"enabled": False}, **REPRODUCTION.get(name, {})}, base=config)
    return config_from_dict({"planner": {"sigma0": PAPER_SIGMA0}}, base=config) if paper else config


def reproduce(out: Path, *, paper: bool = False, steps: int | None = None, progress: bool = True,
              environments: tuple[str, ...] = ENVIRONMENTS) -> list[dict]:
    """Run every environment; write recordings, figures and a summary table into ``out``."""
    out = Path(out)
    rows = []
    for name in environments:
        config = environment_config(name, paper)
        if steps is not None:  # validated as a file's value is
            config = config_from_dict({"explore": {"max_steps": steps}}, base=config)
        scene = Scene.load(name)
        summary = run_exploration(scene, config, scene_label=name, record=out / f"{name}.rrd",
                                  summary=out / f"{name}.json", progress=progress)
        figures = write_report(out / f"{name}.rrd", out / name)
        rows.append({
            "environment": name, "coverage": summary["coverage"], "steps": summary["steps"],
            "sim_time_s": summary["sim_time_s"], "path_length_m": summary["path_length_m"],
            "entropy": summary["entropy"][-1], "tsdf_cells": summary["tsdf_cells"],
            "seen_cells": summary["seen_cells"],
            "median_plan_ms": 1000.0 * float(np.median(summary["plan_time_s"])) if summary["plan_time_s"] else 0.0,
            "stop_reason": summary["stop_reason"], "paper_time_s": PAPER_TIMES[name],
            # Ground truth (evaluation): the clearance kept, and whether it is the radius less half a voxel.
            "min_clearance_m": summary["min_clearance_m"],
            "clearance_kept": summary["min_clearance_m"] >= config.robot.radius - 0.5 * config.map.voxel_size,
            "figures": {k: str(v) for k, v in figures.items()},
        })
        print(f"{name}: coverage {summary['coverage'] * 100:.1f}% after {summary['sim_time_s']:.0f} s "
              f"({summary['stop_reason']})")
    lines = ["| environment | coverage | steps | simulated time (s) | paper's last snapshot (s) | path (m) "
             "| final entropy (nats) | TSDF cells | seen cells | median plan (ms) | min clearance (m) | stop |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        paper_t = "-" if r["paper_time_s"] is None else f"{r['paper_time_s']:.0f}"
        lines.append(f"| {r['environment']} | {r['coverage'] * 100:.1f}% | {r['steps']} | {r['sim_time_s']:.0f} "
                     f"| {paper_t} | {r['path_length_m']:.1f} | {r['entropy']:.0f} | {r['tsdf_cells']} "
                     f"| {r['seen_cells']} | {r['median_plan_ms']:.1f} | {r['min_clearance_m']:.3f}"
                     f"{'' if r['clearance_kept'] else ' (below radius - half a voxel)'} | {r['stop_reason']} |")
    settings = "paper (sigma0 = 0.001)" if paper else "default"
    (out / "summary.md").write_text(f"# 2D reproduction, {settings} settings\n\n" + "\n".join(lines) + "\n")
    write_json(out / "summary.json", {"settings": settings, "runs": rows})
    return rows
