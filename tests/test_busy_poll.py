"""Spin-then-sleep receiving (wbik_client/protocol.py) on real Zenoh channels: the solve worker and the
client poll first, then block; either way every request is answered, in order, and a closed
channel still ends the wait (no service, or a service shutting down while it polls)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from wbik.core import Configuration, load_robot
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import solve_pb2

from wbik_client import ServiceUnavailable, WbikClient
from wbik_client.protocol import polling, receive


def _peer(router: str) -> zenoh.Session:
    return zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())


@pytest.mark.parametrize("window", [0.0, 0.05])
def test_receive_returns_an_item_that_arrives_within_or_after_the_window(router, window):
    with _peer(router) as session:
        sub = session.declare_subscriber("wbik/test/poll")
        pub = session.declare_publisher("wbik/test/poll")
        time.sleep(0.2)  # let the subscription reach the publisher
        for delay in (0.0, 0.01, 0.12):  # before, inside and (for 50 ms) after the poll window
            timer = threading.Timer(delay, lambda d=delay: pub.put(f"after {d}".encode()))
            timer.start()
            sample = receive(sub.handler, window)
            timer.join()
            assert sample.payload.to_bytes() == f"after {delay}".encode()
        sub.undeclare()


@pytest.mark.parametrize("window", [0.0, 0.002])
def test_receive_raises_once_the_channel_is_closed(router, window):
    with _peer(router) as session:
        replies = session.get("wbik/nobody/here", timeout=0.3)  # no queryable: the get ends empty
        with pytest.raises(zenoh.ZError):
            receive(replies, window)


def _stance(robot):
    stand = Configuration(robot, robot.q_stand)
    return {f: stand.position(f) + np.array([0.0, 0.0, 0.02]) for f in robot.feet}


@pytest.mark.parametrize("poll_s, wait_s", [(0.0, 0.0), (0.001, 0.0), (0.0, 0.002), (0.05, 0.05)])
def test_service_and_client_answer_with_any_poll_windows(router, poll_s, wait_s):
    robot = load_robot("go1")
    app = ServiceApp(AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                                log_dir=None, busy_poll_s=poll_s))
    try:
        assert app.service.busy_poll_s == poll_s
        with WbikClient("go1", connect=[router], timeout=5.0, busy_wait_s=wait_s) as client:
            assert client.wait_for_service(10.0)
            feet = _stance(robot)
            for k in range(20):
                if k % 5 == 4:
                    time.sleep(0.06)  # longer than any window: the worker has gone back to blocking
                reply = client.solve(feet=feet, request_id=f"poll-{k}")
                assert reply.request_id == f"poll-{k}"
                assert reply.status == solve_pb2.SOLVE_STATUS_CONVERGED
                assert reply.max_residual <= 1e-6
        assert app.service.stats.replies == 20 and app.service.stats.errors == 0
    finally:
        t0 = time.monotonic()
        app.close()
    assert not app.service._worker.is_alive(), "the worker did not stop on close()"
    assert time.monotonic() - t0 < 5.0


def test_the_worker_polls_after_back_to_back_requests_and_not_for_a_slower_steady_client(router):
    """With a 50 ms window: requests one after another come within it, and the worker polls after
    each; requests every 150 ms never would, and it does not poll for them."""
    app = ServiceApp(AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                                log_dir=None, busy_poll_s=0.05))
    try:
        with WbikClient("go1", connect=[router], timeout=5.0, busy_wait_s=0.0) as client:
            assert client.wait_for_service(10.0)
            feet = _stance(load_robot("go1"))
            stats = app.service.stats

            def waits_polled(gaps: list[float]) -> int:
                """Requests after these pauses: how many of the worker's waits after them began with a poll."""
                time.sleep(0.01)  # the worker has begun its next wait: counted
                before = stats.polled
                for pause in gaps:
                    time.sleep(pause)
                    client.solve(feet=feet)
                time.sleep(0.01)
                return stats.polled - before

            client.solve(feet=feet)
            assert waits_polled([0.0] * 10) == 10  # each came within the window: a poll after each
            assert waits_polled([0.15] * 6) == 0   # each came 150 ms after the reply before it: none
            assert waits_polled([0.15, 0.0, 0.0]) == 2  # back to back again: polls again
    finally:
        app.close()


def test_close_stops_a_worker_that_is_polling(router):
    """A long window: close() arrives while the worker spins on try_recv, and still ends it."""
    app = ServiceApp(AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                                log_dir=None, busy_poll_s=30.0))
    with WbikClient("go1", connect=[router], timeout=5.0) as client:
        assert client.wait_for_service(10.0)
        assert client.solve(feet=_stance(load_robot("go1"))).status == solve_pb2.SOLVE_STATUS_CONVERGED
    app.close()  # the worker is now 30 s into nothing: polling
    app.service._worker.join(10.0)
    assert not app.service._worker.is_alive()


@pytest.mark.parametrize("wait_s", [0.0, 0.002])
def test_client_without_a_service_raises_unavailable_whatever_its_wait(router, wait_s):
    with WbikClient("go1", namespace="nobody", connect=[router], timeout=0.3, busy_wait_s=wait_s) as client:
        with pytest.raises(ServiceUnavailable):
            client.solve(feet={"FL_foot": [0.2, 0.1, 0.0]})


def test_only_one_thread_of_a_process_polls_at_a_time(router):
    """Two threads wait on two channels with long windows: one polls, the other waits at once,
    and both still get their items."""
    with _peer(router) as session:
        subs = [session.declare_subscriber(f"wbik/test/poll{k}") for k in range(2)]
        pubs = [session.declare_publisher(f"wbik/test/poll{k}") for k in range(2)]
        time.sleep(0.2)
        got: dict[int, bytes] = {}
        threads = [
            threading.Thread(target=lambda k=k: got.__setitem__(k, receive(subs[k].handler, 30.0).payload.to_bytes()))
            for k in range(2)
        ]
        for t in threads:
            t.start()
        time.sleep(0.2)
        assert polling()  # one of them is polling
        for k in (1, 0):
            pubs[k].put(f"item {k}".encode())
        for t in threads:
            t.join(10.0)
        assert got == {0: b"item 0", 1: b"item 1"}
        assert not polling()
        for s in subs:
            s.undeclare()
