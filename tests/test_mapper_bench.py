"""`asv bench mapper` runs end to end and prints its figures (tiny settings; no timing is asserted)."""

import json
import math
import subprocess
import sys

from tests.conftest import ROOT


def test_bench_mapper_prints_one_json_object_per_figure():
    out = subprocess.run([sys.executable, "-m", "asv", "bench", "mapper", "--json", "--frames", "3", "--width", "160",
                          "--height", "120", "--no-jit", "--no-component"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    figs = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    names = {(f["name"], f.get("method")) for f in figs}
    ours = "dense int8 grid (ours)"
    for name in ("pair -> map update rate", "clearance queries", "memory, 40x40x15 m at 0.1 m",
                 "precision (occupied within 1 voxel of geometry)"):
        assert (name, ours) in names, name
    assert ("map insertion p50", "OctoMap (pyoctomap)") in names
    assert ("map insertion p50", "open3d VoxelBlockGrid (TSDF)") in names
    mem = next(f for f in figs if f["name"] == "memory, 40x40x15 m at 0.1 m" and f["method"] == ours)
    assert math.isclose(mem["value"], 400 * 400 * 150 * 2 / 2**20, rel_tol=0.02)
    assert all(f["value"] is None or math.isfinite(f["value"]) for f in figs)
