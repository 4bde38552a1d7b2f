"""``asv bench soak``: the growth arithmetic, and a tiny soak run of the whole command (sim + companion
processes flying the patrol laps) that prints every figure."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from asv.bench.soak import _Tail, growth
from tests.conftest import ROOT


def test_growth_is_measured_after_the_warm_up_on_medians():
    samples = [{"t_s": t, "rss": v} for t, v in [(0, 50), (10, 100), (20, 100), (30, 101), (40, 100), (50, 104),
                                                 (60, 105), (70, 105)]]
    base, end, pct = growth(samples, "rss", 10)
    assert base == 100 and end == 105 and pct == pytest.approx(5.0)
    assert all(math.isnan(x) for x in growth(samples[:1], "rss", 0))


def test_tail_reads_only_complete_new_lines(tmp_path):
    f = tmp_path / "e.jsonl"
    f.write_text('{"a": 1}\n{"a": 2}\n{"a"')
    t = _Tail(f)
    assert [e["a"] for e in t.read()] == [1, 2]
    with open(f, "a") as fh:
        fh.write(': 3}\n')
    assert [e["a"] for e in t.read()] == [3] and t.read() == []


@pytest.mark.scenario
@pytest.mark.slow      # ~30 s of wall time: both processes start, fly, stop
def test_a_tiny_soak_prints_its_figures(tmp_path):
    r = subprocess.run([sys.executable, "-m", "asv", "bench", "soak", "--minutes", "0.3", "--sample-s", "2",
                        "--no-camera", "--json", "--out", str(tmp_path / "soak")], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    figs = {d["name"]: d for d in map(json.loads, r.stdout.splitlines())}
    assert figs["processes alive at end"]["value"] == 2
    assert figs["companion rss after warm-up"]["value"] > 50
    assert "companion rss growth after warm-up" in figs and "event-loop lag max" in figs
    samples = json.loads((tmp_path / "soak" / "soak.json").read_text())
    assert len(samples) >= 5 and samples[-1]["companion_fds"] > 0
