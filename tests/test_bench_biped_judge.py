"""bench_biped's judge: a biped's velocity is read over whole strides (its body sways with each step)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_biped  # noqa: E402


def _swaying_walk(stride: float, vy: float, sway: float, phase: float, seconds: float = 20.0) -> dict:
    """The truth trace of a sideways walk at ``vy`` whose base sways ±``sway`` once per ``stride``."""
    t = np.arange(0.0, seconds + 1e-9, 0.02)
    y = vy * t + sway * np.sin(2.0 * math.pi * t / stride + phase)
    pos = np.column_stack([np.zeros_like(t), y, np.full_like(t, 0.9)])
    return {"t": t.tolist(), "position": pos.tolist(), "rpy": np.zeros((len(t), 3)).tolist(), "fell": None}


def test_the_window_is_whole_strides():
    talos = 2.0 * (0.6 + 0.15)      # Talos' preset: single 0.6 s, double 0.15 s
    assert bench_biped.velocity_window("talos") == pytest.approx(3 * talos)   # 4.5 of the last 5 s
    assert bench_biped.velocity_window("g1") == pytest.approx(5.0)            # five 1 s strides


@pytest.mark.parametrize("phase", [0.0, 0.7, 1.3, 2.5, 4.0])
def test_a_swaying_sideways_walk_reads_its_own_speed(phase):
    """Talos' sideways walk sways ±6.5 cm per 1.5 s stride: over 3⅓ strides (the plain last 5 s) that
    sway reads as up to ±22 % of 0.1 m/s; over whole strides the walk's own speed comes out."""
    scenario = ("vy 0.1 m/s", "talos", "own", (0.0, 0.1, 0.0), None)
    value, unit, passed, _ = bench_biped.judge(scenario, _swaying_walk(1.5, 0.1, 0.065, phase))
    assert unit == "%"
    assert abs(value) < 2.0 and passed


def test_a_walk_that_is_slow_still_fails():
    scenario = ("vy 0.1 m/s", "talos", "own", (0.0, 0.1, 0.0), None)
    value, _, passed, _ = bench_biped.judge(scenario, _swaying_walk(1.5, 0.08, 0.065, 1.0))
    assert value == pytest.approx(-20.0, abs=2.0) and not passed
