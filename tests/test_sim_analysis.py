"""The walk figures the physics benchmarks judge (wbik.sim.analysis.Trace), on synthetic truths."""

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from wbik.sim.analysis import Trace

RATE = 500.0


def _sideways_trace(start_yaw: float, rock: float, turned: float, creep: float, phase: float) -> Trace:
    """1 s standing at ``start_yaw``, then 8 s at 0.2 m/s across it, the trunk's yaw rocking by ``rock``
    (rad, at the trot's 2 Hz, from ``phase``) about ``start_yaw + turned``, the base creeping ``creep``
    (m/s) along the start heading."""
    t = np.arange(0.0, 9.0, 1.0 / RATE)
    walking = t >= 1.0
    c, s = math.cos(start_yaw), math.sin(start_yaw)
    fwd, side = np.array([c, s]), np.array([-s, c])
    tw = np.where(walking, t - 1.0, 0.0)
    xy = np.outer(0.2 * tw, side) + np.outer(creep * tw, fwd)
    yaw = start_yaw + np.where(walking, turned + rock * np.sin(2 * math.pi * 2.0 * tw + phase), 0.0)
    n = len(t)
    position = np.column_stack([xy, np.full(n, 0.28)])
    velocity = np.gradient(position, t, axis=0)
    rpy = np.column_stack([np.zeros(n), np.zeros(n), yaw])
    return Trace(t, position, rpy, velocity, np.gradient(yaw, t), np.zeros((n, 4, 3)), np.ones((n, 4), bool),
                 np.zeros(n))


@settings(max_examples=60, deadline=None)
@given(start_yaw=st.floats(-3.0, 3.0), rock=st.floats(0.0, 0.02), turned=st.floats(-0.02, 0.02),
       creep=st.floats(-0.004, 0.004), phase=st.floats(0.0, 2 * math.pi))
def test_drift_is_the_path_across_the_start_line_whatever_the_trunk_yaw(start_yaw, rock, turned, creep, phase):
    """The drift judges where the base went across the line it started on: per 5 m, 5·creep/0.2,
    however the trunk rocks or stays turned (that is :meth:`Trace.heading_error`)."""
    tr = _sideways_trace(start_yaw, rock, turned, creep, phase)
    h0 = tr.heading_at(1.0)
    assert abs(math.remainder(h0 - start_yaw, 2 * math.pi)) < 1e-9
    seg = tr.between(4.0, 9.0)
    drift = seg.lateral_drift((0.0, 0.2), 5.0, heading=h0)
    assert drift == np.float64(drift) and abs(drift - 5.0 * abs(creep) / 0.2) < 1e-6
    # the trunk's turn is its own figure: the mean of the rocking yaw about the turned heading
    mean_rock = float(np.mean(rock * np.sin(2 * math.pi * 2.0 * (seg.t[seg.window(5.0)] - 1.0) + phase)))
    assert abs(seg.heading_error(h0, 5.0) - (turned + mean_rock)) < 1e-6


def test_one_sample_of_a_rocking_yaw_is_no_reference():
    """Taken in the yaw of the window's first sample (at the crest of a ±0.5° rock), a straight sideways
    path would read 4 cm per 5 m; across the start line it is none."""
    tr = _sideways_trace(0.0, math.radians(0.5), 0.0, 0.0, math.pi / 2)
    seg = tr.between(4.0, 9.0)
    first = float(seg.rpy[0, 2])
    assert abs(first - math.radians(0.5)) < 1e-4
    assert 0.04 < seg.lateral_drift((0.0, 0.2), 5.0, heading=first) < 0.05
    assert seg.lateral_drift((0.0, 0.2), 5.0, heading=tr.heading_at(1.0)) < 1e-9
    assert math.isnan(seg.lateral_drift((0.0, 0.0), 5.0))
