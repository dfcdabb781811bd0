"""The benchmark's interleaved measurement (bench_roundtrip.measure_interleaved and the ``mix``
and ``pipe`` roles of procs.py) on a tiny plan with real server processes: every series gets its
samples, the round trips carry the service's own solve times, nothing errors.

No timing is asserted; ``make bench`` does the measuring.
"""

from __future__ import annotations

import sys
from pathlib import Path

BENCH = Path(__file__).parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_roundtrip  # noqa: E402


def test_every_series_of_an_interleaved_plan_is_measured():
    series = [
        {"name": "solve", "kind": "solve"},
        {"name": "handle", "kind": "handle"},
        {"name": "bare", "kind": "get", "server": "bare", "wait_us": 2000},
        {"name": "rt", "kind": "get", "server": "wbik-nolog", "wait_us": 0, "parse": True},
        {"name": "pipe", "kind": "pipe", "server_poll_us": 1000, "wait_us": 2000},
        {"name": "pipe-solve", "kind": "pipe", "solve": True, "server_poll_us": 0, "wait_us": 0},
        {"name": "solve-cold", "kind": "solve", "server": "bare", "wait_us": 0},
    ]
    n, block = 30, 10
    got = bench_roundtrip.measure_interleaved(series, n, duration=60.0, block=block, reply_size=600)
    assert sorted(got) == sorted(s["name"] for s in series)
    for name, res in got.items():
        assert res["errors"] == 0, name
        # whole rounds: each series ran the same number of blocks, at least n samples
        assert n <= len(res["lat_us"]) <= n + block, name
        assert all(x > 0 for x in res["lat_us"]), name
    # the parsed replies carry the service's own solve time; unparsed series carry none
    assert len(got["rt"]["solve_us"]) == len(got["rt"]["lat_us"])
    assert all(x > 0 for x in got["rt"]["solve_us"])
    assert len(got["rt"]["cpu_us"]) == len(got["rt"]["solve_us"])
    assert all(0 < c <= w for c, w in zip(got["rt"]["cpu_us"], got["rt"]["solve_us"]))
    assert not got["bare"]["solve_us"]
