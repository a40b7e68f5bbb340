"""The planners on the small generated rooms of tests/test_baselines.py (README, Planners):
80 steps each, 2D and 3D; prints the rows of the README table.  Run from the repository root:
``PYTHONPATH=. python tools/baselines_small_rooms.py``."""

import sys, time
sys.path.insert(0, "tests")
from test_baselines import small_room_run, small_room_3d_run
for kind in ("mi_tree", "mi_greedy", "frontier", "nbv"):
    for name, run in (("2D", lambda k: small_room_run(k, 80)[1]), ("3D", lambda k: small_room_3d_run(k, 80))):
        t = time.perf_counter()
        r = run(kind)
        cov = [s.coverage for s in r.steps]
        first = next((i for i, c in enumerate(cov) if c >= 0.9), None)
        print(f"| `{kind}` | {name} | {cov[-1]*100:.1f} % | {first} | {r.steps[-1].path_length_m:.1f} m | {len(r.steps)-1} | {r.stop_reason} | {time.perf_counter()-t:.1f} s |")
