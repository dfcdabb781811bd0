"""A closed loop whose measurements come late: the plan at a measurement's own instant
(wbik.core.walking.plan_history), a latency told, the base's velocity feedback."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core.walking.gait import gait_named
from wbik.core.walking.plan_history import PlanHistory

TROT = gait_named("trot")


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 300), dt=st.sampled_from([0.001, 0.002, 0.004]), back=st.floats(-0.01, 0.4))
def test_at_gives_the_nearest_recorded_tick_kept(n, dt, back):
    h = PlanHistory(span=0.25)
    for k in range(1, n + 1):
        h.record(k * dt, TROT, [0.1 * k % 1.0] * 4, [k % 2 == 0] * 4)
    times = [k * dt for k in range(1, n + 1) if not k * dt < n * dt - 0.25]  # the class's own rule
    assert len(h) == len(times)  # older than the span is let go
    want = n * dt - back
    got = h.at(want)
    assert got is not None
    assert abs(got.time - want) == pytest.approx(min(abs(t - want) for t in times), abs=1e-12)
    assert got.contacts == tuple([round(got.time / dt) % 2 == 0] * 4)


def test_empty_and_backward():
    h = PlanHistory()
    assert h.at(1.0) is None
    h.record(1.0, TROT, [0.0] * 4, [True] * 4)
    with pytest.raises(ValueError, match="goes forward"):
        h.record(0.5, TROT, [0.0] * 4, [True] * 4)
    with pytest.raises(ValueError, match="positive"):
        PlanHistory(span=0.0)


def _late_loop(delay_ticks: int, use_history: bool = True, setpoint_delay: int = 1, repeat: float = 0.0,
               gains: dict | None = None) -> float:
    """Menagerie's Go1 trotting sideways at 0.3 m/s, each measurement reaching the controller
    ``delay_ticks`` ticks after it was taken (its age given exactly; a share ``repeat`` of the ticks
    get the previous one again), each setpoint applied ``setpoint_delay`` ticks late: the achieved
    sideways speed over the last 7 s of 10."""
    from test_closed_loop import _sim
    from wbik.core import load_robot
    from wbik.core.walking import BaseCommand, WalkingController

    sim = _sim("menagerie")
    ctl = WalkingController(load_robot("go1"))
    for name, value in (gains or {}).items():  # the base feedback's gains changed from the defaults
        setattr(ctl.feedback.options.base_gains, name, value)
    if not use_history:
        ctl._plan_history.at = lambda t: None  # the plan at the tick, as before plan_history.py
    sim.reset(ctl.q.copy())
    inbox = collections.deque([sim.measure()] * (delay_ticks + 1), maxlen=delay_ticks + 1)
    outbox: collections.deque = collections.deque()
    rng = np.random.default_rng(3)
    y, handed = [], inbox[0]
    for _ in range(5000):
        handed = handed if rng.random() < repeat else inbox[0]
        s = ctl.tick(0.002, BaseCommand(vy=0.3, gait="trot"), handed, 0.002 * delay_ticks)
        outbox.append(s.motor)
        if len(outbox) > setpoint_delay:
            sim.command(outbox.popleft())
        sim.step(0.002)
        inbox.append(sim.measure())
        t = sim.truth()
        assert t.rpy[0] ** 2 + t.rpy[1] ** 2 < 0.5, f"fell at {t.time:.2f} s"
        y.append(t.base_position[1])
    return float((y[-1] - y[-3500]) / 7.0)


def test_a_late_measurement_is_judged_by_the_plan_of_its_instant():
    """16 ms late, the estimator judged each foot by the plan of the tick: a foot planned down in the last
    16 ms counted as a stance anchor while the measurement still showed it in the air, and the landing
    load asked for a touch the measurement could not have seen yet. Menagerie's Go1 trotting sideways at
    0.3 m/s made 0.200 m/s; judged by the plan of the measurement's instant, 0.268 (at 10 ms both held
    0.29 once the base feedback was softened; at 24 ms 0.091 against 0.204)."""
    with_history = _late_loop(8, True)
    assert abs(with_history - 0.3) <= 0.15 * 0.3, f"{with_history:.3f} m/s for 0.3"
    assert with_history - _late_loop(8, False) > 0.04


@pytest.mark.parametrize("told", [False, True])
def test_a_latency_the_robots_clock_cannot_show_can_be_told(told):
    """The robot's clock shows how much later than the fastest a measurement came, not the least latency
    they all share. Menagerie's Go1 trotting sideways at 0.3 m/s with measurements 16 ± 2 ms late and
    20 % repeated made 0.183 m/s; told the 14 ms floor (``wbik serve --measurement-latency 0.014``), the
    estimate is propagated over it and it makes 0.279 (at 10 ± 2 ms: 0.208 and 0.287 with the stiffer
    base feedback of before, 0.285 either way with today's)."""
    from test_closed_loop import _sim
    from wbik.core import load_robot
    from wbik.core.walking import BaseCommand, WalkingController
    from wbik.sim.link import LinkOptions
    from wbik.sim.lockstep import Lockstep

    run = Lockstep(WalkingController(load_robot("go1")), _sim("menagerie"),
                   link=LinkOptions(latency=0.016, jitter=0.002, repeat=0.2),
                   measurement_latency=0.014 if told else 0.0)
    log = run.run(6.0, BaseCommand(vy=0.3, gait="trot"))
    assert not log.fell
    vy = log.velocity_heading(3.0)[1]
    if told:
        assert abs(vy - 0.3) <= 0.1 * 0.3, f"{vy:.3f} m/s for 0.3"
    else:  # what it costs not to know it (if this passes, the floor no longer matters: say so in the docs)
        assert vy < 0.9 * 0.3, f"{vy:.3f} m/s for 0.3"


def test_the_base_feedback_survives_a_loop_as_late_as_the_wire():
    """Over Zenoh in real time with the benchmarks' degraded link, Menagerie's Go1 trotting sideways at
    0.3 m/s fell into a rocking mode in 4 runs of 8 (−20 to −32 % of the speed, roll 0.11 rad rms): the
    stance forces' PD on roll and pitch (10 rad/s) and on the horizontal velocity (5 s⁻¹) pushed against
    the trunk's rocking a loop's delay too late. In lockstep with the loop as late (setpoints 2 ticks,
    measurements 4 ticks, 20 % repeated): 0.232 m/s with those gains, 0.286 with today's (7 rad/s,
    2.5 s⁻¹; the heading keeps 10 rad/s)."""
    vy = _late_loop(4, setpoint_delay=2, repeat=0.2)
    assert abs(vy - 0.3) <= 0.1 * 0.3, f"{vy:.3f} m/s for 0.3"
    stiff = {"kp_attitude": 100.0, "kd_attitude": 20.0, "kv_xy": 5.0}
    before = _late_loop(4, setpoint_delay=2, repeat=0.2, gains=stiff)
    assert vy - before > 0.03, (vy, before)
