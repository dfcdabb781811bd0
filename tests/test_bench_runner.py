"""The benchmark runner's report code on synthetic rows: table, JSON, plot, module discovery.

No timings are measured or asserted here; ``make bench`` does the measuring.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).parent / "bench"
sys.path.insert(0, str(BENCH))

import report  # noqa: E402
import run as bench_run  # noqa: E402

ROWS = [
    {"section": "roundtrip", "metric": "p50 round trip", "value": 812.25, "unit": "us",
     "anchor": {"name": "bare get p50", "value": 301.0}, "target": "<= 2000 us",
     "passed": True, "samples": [700.0 + i for i in range(300)]},
    {"section": "roundtrip", "metric": "p99 round trip", "value": 2500.0,
     "unit": "us", "target": "<= 2000 us", "passed": False},
    {"section": "fleet", "metric": "robots served", "value": 16,
     "unit": "", "samples": [1.0, 2.0], "samples_label": "all robots"},
    {"section": "cost", "metric": "rss growth", "value": float("nan"), "unit": "%"},
]


def test_check_row_rejects_incomplete_rows():
    with pytest.raises(report.RowError, match="lacks"):
        report.check_row({"section": "x", "metric": "m", "value": 1.0})
    with pytest.raises(report.RowError, match="anchor"):
        report.check_row({"section": "x", "metric": "m", "value": 1.0, "unit": "", "anchor": 3.0})
    assert report.check_row(ROWS[2])["value"] == 16.0
    assert math.isnan(report.check_row({"section": "x", "metric": "m", "value": None, "unit": ""})["value"])


def test_table_has_one_line_per_row_with_values_anchors_and_verdicts():
    rows = [report.check_row(r) for r in ROWS]
    machine = {"cpu": "Test CPU 9000", "cores": 2, "loadavg": [0.1, 0.2, 0.3],
               "python": "3.11.9", "packages": {"placo": "0.10.2"}, "commit": "abc1234"}
    lines = report.table_lines(rows, machine)
    assert "Test CPU 9000" in lines[0] and "2 cores" in lines[0]
    assert "placo 0.10.2" in lines[1]
    body = [ln for ln in lines if ln.startswith("| ") and "metric" not in ln]
    assert len(body) == len(ROWS)
    assert "812 us" in body[0] and "bare get p50 = 301 us" in body[0] and body[0].rstrip(" |").endswith("PASS")
    assert "2,500 us" in body[1] and "FAIL" in body[1]
    assert "n/a" in body[3]
    widths = {len(ln) for ln in lines if ln.startswith("|")}
    assert len(widths) == 1, "table columns are not aligned"
    assert lines[-1] == "targets: 1 of 2 met"


def test_an_anchor_is_written_in_its_own_unit_when_it_has_one():
    row = report.check_row({"section": "x", "metric": "velocity error", "value": 2.0, "unit": "%",
                            "anchor": {"name": "achieved", "value": 0.31, "unit": "m/s"}})
    same = report.check_row({"section": "x", "metric": "p50", "value": 2.0, "unit": "us",
                             "anchor": {"name": "bare", "value": 1.5}})
    lines = report.table_lines([row, same])
    assert "achieved = 0.31 m/s" in lines[2] and "2.00 %" in lines[2]
    assert "bare = 1.50 us" in lines[3]


def test_fmt_value_keeps_three_significant_digits():
    assert report.fmt_value(1234.5678, "us") == "1,235 us"
    assert report.fmt_value(12.345, "ms") == "12.3 ms"
    assert report.fmt_value(0.12345, "%") == "0.12 %"
    assert report.fmt_value(0.000123, "%") == "0.00012 %"
    assert report.fmt_value(float("nan"), "us") == "n/a"


def test_json_document_round_trips_and_moves_samples_out_of_the_rows(tmp_path):
    rows = [report.check_row(r) for r in ROWS]
    doc = report.to_document(rows, {"cpu": "x"}, [{"module": "boom", "error": "RuntimeError: no"}], ["--quick"])
    path = report.write_json(tmp_path / "out" / "bench.json", doc)
    back = json.loads(path.read_text())
    assert [r["metric"] for r in back["rows"]] == [r["metric"] for r in ROWS]
    assert all("samples" not in r for r in back["rows"])
    assert back["rows"][3]["value"] is None  # NaN is written as null, the file stays strict JSON
    assert back["distributions"][0]["count"] == 300 and back["distributions"][0]["samples"][:2] == [700.0, 701.0]
    assert [d["metric"] for d in back["distributions"]] == ["p50 round trip", "all robots"]
    assert all("samples_label" not in r for r in back["rows"])
    assert back["errors"][0]["module"] == "boom" and back["argv"] == ["--quick"]


def test_legend_label_drops_percentile_prefix_and_repeated_count():
    assert report._label({"metric": "p50 round trip (n=300)", "count": 300}) == "round trip (n=300)"
    assert report._label({"metric": "p99.9 bare get", "count": 5}) == "bare get (n=5)"


def test_downsample_bounds_the_stored_samples():
    kept = report._downsample(list(range(100_000)), 1000)
    assert len(kept) == 1000 and kept[0] == 0 and kept == sorted(kept) and kept[-1] >= 99_000


def test_plot_writes_a_png(tmp_path):
    doc = report.to_document([report.check_row(r) for r in ROWS], {})
    png = report.plot_distributions(tmp_path / "latency.png", doc["distributions"], "synthetic")
    assert png is not None and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert report.plot_distributions(tmp_path / "none.png", []) is None


def test_runner_discovers_selects_and_survives_a_failing_module(tmp_path, monkeypatch, capsys):
    (tmp_path / "bench_good.py").write_text(
        "def run(args):\n"
        "    args.progress('working')\n"
        "    return [{'section': 'good', 'metric': 'answer', 'value': 42, 'unit': '', 'samples': [1.0, 2.0, 3.0]}]\n"
    )
    (tmp_path / "bench_bad.py").write_text("def run(args):\n    raise RuntimeError('broken on purpose')\n")
    (tmp_path / "helper.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    names = bench_run.discover(tmp_path)
    assert names == ["bad", "good"]
    assert bench_run.select(names, ["good"]) == ["good"]
    with pytest.raises(SystemExit, match="unknown"):
        bench_run.select(names, ["nope"])
    args = bench_run.parse_args(["--quick", "--out", str(tmp_path / "o")])
    rows, errors = bench_run.run_modules(names, args)
    assert [r["metric"] for r in rows] == ["answer"] and rows[0]["value"] == 42.0
    assert len(errors) == 1 and errors[0]["module"] == "bad" and "broken on purpose" in errors[0]["error"]
    assert "good: working" in capsys.readouterr().err
