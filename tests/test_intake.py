"""Measurements as a network delivers them (core.estimation.intake): order, repeats, gaps, the robot's clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core.estimation.intake import MeasurementIntake
from wbik.core.measurement import Measurement


def meas(t: float) -> Measurement:
    return Measurement(time=t, joint_positions=np.zeros(12))


# measurements k = 1..n taken at k·2 ms, each delivered after a latency, some lost, some sent twice
arrivals = st.lists(st.tuples(st.floats(0.0, 0.02), st.booleans(), st.booleans()), min_size=2, max_size=80)


@settings(max_examples=200, deadline=None)
@given(arrivals, st.floats(-1e4, 1e4))
def test_the_newest_wins_and_every_arrival_is_counted_once(plan, clock_offset):
    """Whatever the order: the newest measurement is the latest taken of those that arrived; every
    arrival is new, a repeat or old; the sequence numbers never seen are the lost ones; the estimated
    offset is the fastest arrival's."""
    intake = MeasurementIntake(window=10.0)
    sent = []
    for k, (latency, lost, twice) in enumerate(plan, start=1):
        if lost:
            continue
        t = k * 0.002
        for copy in range(2 if twice else 1):
            sent.append((t + clock_offset + latency + copy * 1e-4, k, t))
    sent.sort()
    verdicts = [intake.offer(meas(t), k, arrive) for arrive, k, t in sent]
    c = intake.counts
    assert c.received == len(sent) == c.new + c.repeated + c.out_of_order
    assert verdicts.count("new") == c.new
    if not sent:
        return
    newest_k = max(k for _, k, _ in sent)
    assert intake.latest_sequence == newest_k and intake.latest.time == pytest.approx(newest_k * 0.002)
    # a measurement is new when no later-taken one arrived before it
    expected_new, seen = 0, -1
    for _arrive, k, _t in sent:
        if k > seen:
            expected_new, seen = expected_new + 1, k
    assert c.new == expected_new
    fastest = min(a - t for a, _k, t in sent)
    assert intake.offset == pytest.approx(fastest, abs=1e-9)


def test_lost_measurements_are_the_gaps_in_the_sequence():
    intake = MeasurementIntake()
    for k in (1, 2, 5, 6, 10):
        intake.offer(meas(0.002 * k), k, 100.0 + 0.002 * k)
    assert intake.counts.gaps == 2 + 3
    assert intake.counts.new == 5


def test_age_is_the_delay_beyond_the_fastest_measurement():
    """Clocks with different origins: the age at the controller's `now` counts from the measurement's
    instant on the robot's clock, mapped through the fastest arrival; the floor is added."""
    intake = MeasurementIntake(latency_floor=0.001)
    intake.offer(meas(5.000), 1, 1000.0007)  # 0.7 ms on the way: the fastest
    intake.offer(meas(5.002), 2, 1000.0067)  # 4.7 ms: 4 ms late
    assert intake.offset == pytest.approx(995.0007)
    assert intake.latency() == pytest.approx(0.004 + 0.001)
    assert intake.age(1000.0100) == pytest.approx(0.0100 - 0.0020 - 0.0007 + 0.001)


def test_unstamped_measurements_take_their_arrival_time():
    intake = MeasurementIntake()
    assert intake.offer(meas(math.nan), 1, 7.0) == "new"
    assert intake.offer(meas(math.nan), 2, 7.002) == "new"
    assert not intake.stamped and intake.latest.time == 7.002 and intake.age(7.005) == pytest.approx(0.003)


def test_a_clock_that_stood_still_is_followed_and_one_that_went_back_restarts():
    """A paused simulator (its clock stood still while the controller's ran on): every measurement
    looks 0.6 s late until the shift is confirmed, then ages are small again. A clock far back (the
    robot restarted) starts the intake again."""
    intake = MeasurementIntake()
    t = 10.0  # the robot's clock, 10 s after its start
    for k in range(1, 101):
        t += 0.002
        intake.offer(meas(t), k, 50.0 + t)
    assert intake.age(50.0 + t) == pytest.approx(0.0, abs=1e-12)
    pause = 0.6
    ages = []
    for k in range(101, 161):
        t += 0.002
        intake.offer(meas(t), k, 50.0 + pause + t)
        ages.append(intake.age(50.0 + pause + t))
    assert ages[0] == pytest.approx(pause) and ages[-1] == pytest.approx(0.0, abs=1e-12)
    assert intake.counts.clock_shifts == 1 and intake.counts.out_of_order == 0
    assert intake.offer(meas(0.002), 1, 60.0) == "new"  # the robot started again from 0
    assert intake.counts.restarts == 1 and intake.latest.time == 0.002


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="window"):
        MeasurementIntake(window=0.0)
    with pytest.raises(ValueError, match="floor"):
        MeasurementIntake(latency_floor=-1.0)
    with pytest.raises(ValueError, match="finite"):
        MeasurementIntake().offer(meas(math.inf), 1, 0.0)
