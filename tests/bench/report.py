"""The benchmark report: one table, a JSON file and a PNG of the latency distributions.

A benchmark module returns rows, plain dicts::

    {"section": "roundtrip", "metric": "p50 solve round trip", "value": 1234.5, "unit": "us",
     "anchor": {"name": "bare get p50", "value": 300.0},      # optional: measured in the same run
                                                                #   (its "unit" if not the row's)
     "target": "<= bare + 1.5 x solve", "passed": True,         # optional
     "samples": [...],                                          # optional: raw latencies (unit) for the plot
     "samples_label": "..."}                                    # optional: their legend entry (default: metric)

This module only formats what it is given: it measures nothing, so it is tested on synthetic rows.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import subprocess
import sys
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

REQUIRED = ("section", "metric", "value", "unit")
PACKAGES = ("eclipse-zenoh", "placo", "pin", "pin-pink", "qpsolvers",
            "proxsuite", "osqp", "daqp", "numpy", "protobuf", "mcap", "mujoco")
MAX_PLOT_SAMPLES = 20_000   # per distribution kept in the JSON file


class RowError(ValueError):
    pass


def check_row(row: dict, source: str = "?") -> dict:
    """Validate one row; returns it with ``value`` as a float (NaN stands for 'not measured')."""
    if not isinstance(row, dict):
        raise RowError(f"{source}: a row must be a dict, got {type(row).__name__}")
    missing = [k for k in REQUIRED if k not in row]
    if missing:
        raise RowError(f"{source}: row {row.get('metric', row)!r} lacks {missing}")
    out = dict(row)
    out["value"] = float(row["value"]) if row["value"] is not None else math.nan
    anchor = row.get("anchor")
    if anchor is not None:
        if not (isinstance(anchor, dict) and "name" in anchor and "value" in anchor):
            raise RowError(f"{source}: anchor of {row['metric']!r} must be a dict with name and value")
        out["anchor"] = {"name": str(anchor["name"]), "value": float(anchor["value"]),
                         "unit": str(anchor.get("unit", row["unit"]))}
    if "passed" in row and row["passed"] is not None:
        out["passed"] = bool(row["passed"])
    return out


def machine_info() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, load, Python, package versions, commit."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=5, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    from wbik.server import cpu_latency

    why_not = cpu_latency.unavailable()
    try:
        idle_driver = Path("/sys/devices/system/cpu/cpuidle/current_driver").read_text().strip()
    except OSError:
        idle_driver = "?"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        # what wbik serve's CPU wake-up latency request can do here (README: CPUs kept awake while busy)
        "cpu_latency": "kept awake while busy" if why_not is None else f"not asked ({why_not})",
        "cpuidle_driver": idle_driver,
        "loadavg": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": versions,
        "commit": commit,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def fmt_value(value: float, unit: str = "") -> str:
    """Short human form: 3 significant digits, thousands kept whole."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    v = float(value)
    if v == 0:
        s = "0"
    elif abs(v) >= 1000:
        s = f"{v:,.0f}"
    elif abs(v) >= 100:
        s = f"{v:.0f}"
    elif abs(v) >= 10:
        s = f"{v:.1f}"
    elif abs(v) >= 0.01:
        s = f"{v:.2f}"
    else:
        s = f"{v:.2g}"
    return f"{s} {unit}".rstrip()


def _verdict(row: dict) -> str:
    if "passed" not in row or row["passed"] is None:
        return ""
    return "PASS" if row["passed"] else "FAIL"


def table_lines(rows: Iterable[dict], machine: dict | None = None) -> list[str]:
    """The report as aligned text lines (markdown-compatible table)."""
    rows = list(rows)
    header = ("section", "metric", "value", "anchor (same run)", "target", "")
    body = []
    for r in rows:
        anchor = r.get("anchor")
        a = f"{anchor['name']} = {fmt_value(anchor['value'], anchor.get('unit', r['unit']))}" if anchor else ""
        body.append((str(r["section"]), str(r["metric"]), fmt_value(r["value"], str(r["unit"])),
                     a, str(r.get("target") or ""), _verdict(r)))
    widths = [max([len(header[i])] + [len(b[i]) for b in body]) for i in range(len(header))]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    out = []
    if machine:
        pk = ", ".join(f"{k} {v}" for k, v in machine.get("packages", {}).items() if v)
        out.append(f"machine: {machine.get('cpu')}, {machine.get('cores')} cores, load {machine.get('loadavg')}; "
                   f"Python {machine.get('python')}; commit {machine.get('commit') or '?'}; {machine.get('date', '')}")
        out.append(f"packages: {pk}")
        out.append(f"CPUs: {machine.get('cpu_latency', '?')} (idle driver {machine.get('cpuidle_driver', '?')})")
        out.append("")
    out.append(line(header))
    out.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    out.extend(line(b) for b in body)
    verdicts = [r["passed"] for r in rows if r.get("passed") is not None]
    if verdicts:
        out.append("")
        out.append(f"targets: {sum(verdicts)} of {len(verdicts)} met")
    return out


def _downsample(samples: list[float], n: int = MAX_PLOT_SAMPLES) -> list[float]:
    if len(samples) <= n:
        return [float(x) for x in samples]
    step = len(samples) / n
    return [float(samples[int(i * step)]) for i in range(n)]


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item"):  # numpy scalar
        return _jsonable(x.item())
    return x


def to_document(rows: Iterable[dict], machine: dict, errors: list[dict] | None = None,
                argv: list[str] | None = None) -> dict:
    """The JSON document: machine, rows (without samples), distributions (downsampled samples)."""
    table, dists = [], []
    for row in rows:
        r = dict(row)
        samples = r.pop("samples", None)
        if samples is None:
            r.pop("samples_label", None)
        table.append(r)
        if samples is not None and len(samples):
            label = r.pop("samples_label", None) or r["metric"]
            dists.append({"section": r["section"], "metric": label, "unit": r["unit"],
                          "count": len(samples), "samples": _downsample(list(samples))})
    return _jsonable({"machine": machine, "argv": argv or sys.argv[1:],
                      "rows": table, "distributions": dists, "errors": errors or []})


def write_json(path: str | Path, document: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1, allow_nan=False))
    return path


def _label(d: dict) -> str:
    """A legend entry: the metric without its percentile prefix and sample count, then the count."""
    m = re.sub(r"\s*\(n=\d+\)", "", str(d["metric"]))
    m = re.sub(r"^(p50|p99(\.9)?|max|mean)\s+", "", m)
    return f"{m} (n={d['count']})"


def plot_distributions(path: str | Path, distributions: list[dict], title: str = "") -> Path | None:
    """One PNG: per section, an empirical CDF of each distribution (log-x). None if nothing to plot."""
    dists = [d for d in distributions if d.get("samples")]
    if not dists:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sections = list(dict.fromkeys(d["section"] for d in dists))
    cols = 1 if len(sections) == 1 else 2
    nrows = math.ceil(len(sections) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(7.5 * cols, 4.0 * nrows), squeeze=False)
    for ax in axes.flat[len(sections):]:
        ax.set_visible(False)
    for ax, sec in zip(axes.flat, sections):
        for d in (d for d in dists if d["section"] == sec):
            x = np.sort(np.asarray(d["samples"], dtype=float))
            x = x[np.isfinite(x)]
            if x.size == 0:
                continue
            y = np.arange(1, x.size + 1) / x.size
            ax.plot(np.maximum(x, 1e-3), y, label=_label(d), lw=1.2)
        ax.set_title(sec, fontsize=10)
        ax.set_xscale("log")
        ax.set_xlabel(", ".join(sorted({d["unit"] for d in dists if d["section"] == sec})))
        ax.set_ylabel("fraction ≤ x")
        ax.axhline(0.99, color="0.6", lw=0.6, ls=":")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
