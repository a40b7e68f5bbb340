"""tools/warmup.py (issue 12: the numba kernels' first compilation): the two halves
together reach every kernel a 2D and a 3D run call at their top level, through a run's own
objects, so that the cache they fill is the one the run loads."""

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "warmup.py"

from volexplore.kernels import TOP_LEVEL, uncached_kernels

# Both halves of the warm-up in one process, then the signatures each top-level kernel holds.
WARM = f"""
import importlib, runpy, sys
tool = runpy.run_path({str(TOOL)!r})
for half in tool["HALVES"]:
    tool["compile_half"](half)

def signatures():
    return {{name: list(getattr(importlib.import_module(name.split(":")[0]), name.split(":")[1]).signatures)
             for name in {list(TOP_LEVEL)!r}}}
"""

PROBE = WARM + """
for name, sigs in signatures().items():
    if not sigs:
        print("not compiled:", name)
"""


def test_the_two_halves_compile_every_top_level_kernel():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "not compiled" not in out.stdout, out.stdout


RUN_PROBE = WARM + """
from volexplore.config import PLANNER_KINDS, config_from_dict
from volexplore.explorer import Explorer
from volexplore.runner import scene_config
from volexplore.world import World
import volexplore as vx

before = signatures()
for name in ("office", "intel"):
    for kind in PLANNER_KINDS:
        # The tree finds nothing worth INFOMIN at once, so the global layer plans from the first step.
        config = config_from_dict({"explore": {"look_around": False, "max_steps": 4, "map_log_every": 2},
                                   "planner": {"kind": kind, "info_min": 1e9}}, scene_config(name, None))
        explorer = Explorer(World(vx.Scene.load(name), config.seed), config)
        result = explorer.run()
        assert kind != "mi_tree" or any(step.frontier_step for step in result.steps), name
        if not explorer.planar:
            explorer.agent.tsdf.extract_mesh()
for name, sigs in signatures().items():
    extra = [str(s) for s in sigs if s not in before[name]]
    if extra:
        print("compiled by the run:", name, extra)
"""


def test_a_run_calls_the_kernels_with_the_signatures_the_warmup_compiled():
    """A 3D and a 2D run of each planner (the paper's with its global layer planning from the
    first step), with map logs, after the two halves: no kernel is called with a signature the
    warm-up did not compile (it would compile in the user's first command: a strided pose
    column once cost the office run 14 s)."""
    out = subprocess.run([sys.executable, "-c", RUN_PROBE], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "compiled by the run" not in out.stdout, out.stdout


def test_an_unknown_argument_is_a_one_line_usage_error():
    out = subprocess.run([sys.executable, str(TOOL), "--half", "everything"], capture_output=True, text=True)
    assert out.returncode != 0 and "usage:" in out.stderr and out.stderr.count("\n") == 1


def test_a_cold_cache_is_told_apart_from_a_warm_one(tmp_path):
    """The notice of the first compilation reads numba's cache index: with an empty cache
    directory every top-level kernel is uncached; in the tree's own cache (filled by the
    suite's runs, or tools/warmup.py) none is."""
    probe = "from volexplore.kernels import uncached_kernels; print(len(uncached_kernels()))"
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    cold = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=300)
    assert cold.returncode == 0, cold.stderr[-2000:]
    assert int(cold.stdout) == len(TOP_LEVEL)
    subprocess.run([sys.executable, "-c", PROBE], check=True, capture_output=True, timeout=900)  # warm it
    assert uncached_kernels() == []
