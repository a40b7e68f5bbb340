"""tools/check_viewpoints.py (issue 11): the global layer's viewpoint test against real
look-arounds rendered from ground truth, on a saved map of a builtin scene."""

import runpy
import sys
from pathlib import Path

from volexplore.cli import main

TOOL = Path(__file__).resolve().parents[1] / "tools" / "check_viewpoints.py"


def test_the_viewpoint_check_reports_the_tests_precision_on_a_saved_map(tmp_path, monkeypatch, capsys):
    """Three steps of the office (its look-around under way), the map saved; the tool checks
    its two largest clusters: a row per cluster and the totals, and the ray cast's voxels in
    sight are mostly revealed by the real look-around (precision above a half: the test is
    worth its name; the office's 150-step map gave 0.65, the building's 0.97)."""
    saved = tmp_path / "m.npz"
    assert main(["explore", "office", "--steps", "3", "--quiet", "--save-map", str(saved)]) == 0
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["check_viewpoints.py", "office", str(saved), "--clusters", "2"])
    runpy.run_path(str(TOOL), run_name="__main__")
    out = capsys.readouterr().out
    total = [line for line in out.splitlines() if line.startswith("all:")]
    assert len(total) == 1, out
    precision = float(total[0].split("precision ")[1].split(",")[0])
    assert 0.5 < precision <= 1.0, out
