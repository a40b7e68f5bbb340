"""tools/warmup.py (issue 12: the numba kernels' first compilation): the two halves
together reach every kernel a 2D and a 3D run call at their top level, through a run's own
objects, so that the cache they fill is the one the run loads."""

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "warmup.py"

# The kernels a run calls from Python (the others are compiled into these).
TOP_LEVEL = ["volexplore.kernels.integration:incidence_factors", "volexplore.kernels.integration:depth_tiles",
             "volexplore.kernels.integration:candidate_blocks", "volexplore.kernels.integration:integrate_blocks",
             "volexplore.kernels.queries:ball_known_free", "volexplore.kernels.queries:frontier_keys",
             "volexplore.kernels.queries:visible_unknown", "volexplore.kernels.queries:near_tsdf",
             "volexplore.kernels.prediction:predict_depths", "volexplore.kernels.prediction:band_measurements",
             "volexplore.kernels.prediction:pack", "volexplore.kernels.prediction:tree_values",
             "volexplore.frontier:wavefront"]

PROBE = f"""
import importlib, runpy, sys
tool = runpy.run_path({str(TOOL)!r})
for half in tool["HALVES"]:
    tool["compile_half"](half)
for name in {TOP_LEVEL!r}:
    module, attr = name.split(":")
    if not getattr(importlib.import_module(module), attr).signatures:
        print("not compiled:", name)
"""


def test_the_two_halves_compile_every_top_level_kernel():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "not compiled" not in out.stdout, out.stdout


def test_an_unknown_argument_is_a_one_line_usage_error():
    out = subprocess.run([sys.executable, str(TOOL), "--half", "everything"], capture_output=True, text=True)
    assert out.returncode != 0 and "usage:" in out.stderr and out.stderr.count("\n") == 1
