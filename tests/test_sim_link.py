"""The simulator's measurement link (wbik.sim.link): what it does to measurements, seeded, and the
same link over Zenoh against a real `wbik serve`'s stream, which counts what it received."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh

from helpers import Collector
from wbik.core import load_robot
from wbik.server.stream import StreamOptions, StreamService
from wbik.server.zenoh_config import ZenohOptions
from wbik.sim import Simulation
from wbik.sim.link import LinkOptions, MeasurementLink
from wbik.sim.node import SimNode
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs


def _run(options: LinkOptions, n: int = 20000, period: float = 0.002):
    link: MeasurementLink[int] = MeasurementLink(options)
    arrivals = []
    for k in range(n):
        t = k * period
        if link.wants(t):
            link.send(k, t)
        arrivals += [(t, item) for item in link.due(t)]
    return link, arrivals


def test_shares_latency_and_overtaking_are_what_was_asked():
    link, arrivals = _run(LinkOptions(latency=0.005, jitter=0.002, repeat=0.2, drop=0.01, seed=7))
    c = link.counts
    assert c.measured == 20000 and c.sent + c.dropped == c.measured
    assert c.dropped / c.measured == pytest.approx(0.01, abs=0.003)
    assert c.repeated / c.sent == pytest.approx(0.2, rel=0.05)
    _link, arrivals = _run(LinkOptions(latency=0.005, jitter=0.002, seed=7))
    items = [item for _, item in arrivals]
    delays = np.array([t - item * 0.002 for t, item in arrivals])
    # each arrives within latency ± jitter, rounded up to the 2 ms tick that reads it
    assert delays.min() >= 0.003 - 1e-9 and delays.max() <= 0.007 + 0.002 + 1e-9
    assert delays.mean() == pytest.approx(0.005 + 0.001, abs=2e-4)
    overtaken = sum(1 for a, b in zip(items, items[1:]) if b < a)
    assert overtaken > 100, "a jitter above half the period must make measurements overtake one another"


def test_a_slower_robot_measures_at_its_own_rate_and_the_draws_repeat_with_the_seed():
    link, _ = _run(LinkOptions(rate=250.0), n=1000)
    assert link.counts.measured == 500
    a = _run(LinkOptions(latency=0.004, jitter=0.003, repeat=0.3, drop=0.05, seed=1), n=3000)[1]
    b = _run(LinkOptions(latency=0.004, jitter=0.003, repeat=0.3, drop=0.05, seed=1), n=3000)[1]
    c = _run(LinkOptions(latency=0.004, jitter=0.003, repeat=0.3, drop=0.05, seed=2), n=3000)[1]
    assert a == b and a != c


@pytest.mark.parametrize("bad", [{"latency": -0.001}, {"jitter": 2.0}, {"repeat": 1.0}, {"drop": -0.1},
                                 {"rate": 0.5}])
def test_bad_link_options_are_refused(bad):
    with pytest.raises(ValueError):
        MeasurementLink(LinkOptions(**bad))


@pytest.mark.slow
def test_the_stream_counts_what_a_degraded_link_delivers(router):
    """`wbik sim`'s node with a hostile link against a stream service: the loop closes, and its
    RobotState counts repeats, overtaken and lost measurements, fused and propagated ticks and the
    latency — none of them as rejected measurements."""
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    other = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    stream = StreamService(serve, load_robot("go1"), options=StreamOptions(idle_rate=0))
    link = LinkOptions(latency=0.006, jitter=0.003, repeat=0.2, drop=0.05, seed=5)
    try:
        states = Collector(other, keyexprs.state("go1"), stream_pb2.RobotState)
        with SimNode(Simulation.for_robot("go1"), other, "go1", rate=500.0, link=link) as node:
            s = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED and m.measurement.lost > 0
                            and m.measurement.out_of_order > 0, 30.0)
            assert s is not None, f"{states.latest().measurement}"
            time.sleep(1.0)
            s = states.latest()
            ms = s.measurement
            assert ms.repeated > 0 and ms.rejected == 0
            assert ms.fused_ticks > 0 and ms.propagated_ticks > 0
            assert ms.latency >= 0.0 and ms.age >= 0.0  # how large is the machine's business: not asserted here
            assert node.link.counts.dropped > 0
    finally:
        stream.close()
        other.close()
        serve.close()
