"""tools/trace_steps.py (issue 11): a step-by-step trace of a run, as a Parquet table."""

import runpy
import sys
from pathlib import Path

import pyarrow.parquet as pq

from volexplore.tsdf import GaussianTSDF

TOOL = Path(__file__).resolve().parents[1] / "tools" / "trace_steps.py"


def test_the_trace_has_a_row_per_step_and_sums_them_per_window(tmp_path, monkeypatch, capsys):
    """Six steps of the office: its look-around's first six turns (no plan), one row each,
    the coverage never falling, the map saved at step 4 and loadable; the summary's one
    window counts the six steps as the look-around's."""
    out = tmp_path / "t.parquet"
    monkeypatch.setattr(sys, "argv", ["trace_steps.py", "office", "--steps", "6", "--out", str(out),
                                      "--save-map-at", "4", "--window", "10"])
    runpy.run_path(str(TOOL), run_name="__main__")
    rows = pq.read_table(out).to_pylist()
    assert [r["step"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert {r["kind"] for r in rows} == {"look-around"}
    assert all(b["coverage"] >= a["coverage"] for a, b in zip(rows, rows[1:])) and rows[-1]["coverage"] > 0
    assert GaussianTSDF.load(out.with_suffix(".4.npz")).voxel_size == 0.05
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and "steps     1-    6" in lines[0] and "look-around 6" in lines[0], lines
