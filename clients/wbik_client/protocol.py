"""The wbik protocol on Zenoh, shared by the service and its clients: key expressions, session
configuration, and how a waiting thread takes the next message.

This module needs eclipse-zenoh alone; the messages are the protobuf classes in ``wbik.v1``
(generated from ``schemas/wbik/v1/``). The service imports it too, so a key expression or a session
setting is written down once, here.

Key expressions (one namespace per robot, ``wbik/<ns>/...``; ``<ns>`` is the robot name unless the
service was given another namespace):

=============================  =============================  ====================================================
key                            kind                           payload
=============================  =============================  ====================================================
``solve``                      queryable                      SolveRequest → SolveReply / ErrorReply (reply_err)
``info``                       queryable                      any payload → RobotInfo
``cmd/base``                   subscribed (latest wins)       BaseCommand
``cmd/feet``                   subscribed                     FeetCommand
``measured``                   subscribed                     RobotMeasurement
``joints``                     published every tick           JointSetpoints
``state``                      published every tick           RobotState
``alive/<instance>``           liveliness token               one per running service instance (its solve server)
``alive/<instance>/stream``    liveliness token               that instance's walking loop, while it ticks
``takeover/<instance>``        liveliness token               a service that took the namespace over (any other
                                                              instance on it stops: one owner per robot)
=============================  =============================  ====================================================

Waiting ("spin, then sleep"): on a virtual machine a CPU that has nothing to run for more than
~200 µs is halted by the hypervisor; waking it and refilling its caches cost more than a whole
solve. A thread that expects its next item soon (the solve worker between requests; a client
waiting for its reply) therefore polls the channel for a short window before it blocks, and stays
on a CPU that is awake and warm. The poll yields the CPU and the GIL at every turn
(``os.sched_yield``); at most one thread per process polls at a time, so a process never spends
more than one CPU polling and its threads do not fight over the GIL.
"""

from __future__ import annotations

import json
import os
import re
import threading
import time

import zenoh

PREFIX = "wbik"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# When a router a session joined goes away, the session redials every connect endpoint, backing off
# from 100 ms to at most this period (Zenoh's own default, up to 4 s, left a restarted router unused
# for seconds).
RECONNECT_MAX_MS = 500
# Largest message a session accepts (Zenoh's transport/link/rx/max_message_size, default 1 GiB):
# anything bigger is dropped by Zenoh before the application sees it.
MAX_MESSAGE_BYTES = 16 << 20

_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


# -- key expressions -----------------------------------------------------------------------------
def check_robot_name(robot: str) -> str:
    """``robot`` if it is a valid key-expression chunk (letters, digits, ``_`` and ``-``), else ValueError."""
    if not isinstance(robot, str) or not _NAME.match(robot):
        raise ValueError(f"robot name {robot!r} is not a valid key-expression chunk (letters, digits, _ and - only)")
    return robot


def namespace(ns: str) -> str:
    """Everything of one service: ``wbik/<ns>`` (its log's topics are these keys with a leading ``/``)."""
    return f"{PREFIX}/{ns}"


def solve(ns: str) -> str:
    """Queryable: SolveRequest → SolveReply (reply) or ErrorReply (reply_err)."""
    return f"{PREFIX}/{ns}/solve"


def info(ns: str) -> str:
    """Queryable: any payload → RobotInfo (frames, joints and limits, feet and their standing positions)."""
    return f"{PREFIX}/{ns}/info"


def alive(ns: str, instance: str) -> str:
    """Liveliness token of one service instance."""
    return f"{PREFIX}/{ns}/alive/{instance}"


def alive_any(ns: str) -> str:
    return f"{PREFIX}/{ns}/alive/*"


def alive_all(ns: str) -> str:
    """Every liveliness token of every service instance of ``ns``, their walking loops' included."""
    return f"{PREFIX}/{ns}/alive/**"


def takeover(ns: str, instance: str) -> str:
    """Liveliness token of a service that took ``ns`` over (``wbik serve --take-over``): any other
    instance on ``ns`` that sees it appear stops."""
    return f"{PREFIX}/{ns}/takeover/{instance}"


def takeover_any(ns: str) -> str:
    return f"{PREFIX}/{ns}/takeover/*"


def alive_stream(ns: str, instance: str) -> str:
    """Liveliness token of one service instance's walking loop: present while the loop ticks."""
    return f"{PREFIX}/{ns}/alive/{instance}/stream"


def cmd_base(ns: str) -> str:
    """Subscribed by the walking stream: BaseCommand (the latest one wins)."""
    return f"{PREFIX}/{ns}/cmd/base"


def cmd_feet(ns: str) -> str:
    """Subscribed by the walking stream: FeetCommand (direct foot targets)."""
    return f"{PREFIX}/{ns}/cmd/feet"


def joints(ns: str) -> str:
    """Published by the walking stream every control tick: JointSetpoints."""
    return f"{PREFIX}/{ns}/joints"


def state(ns: str) -> str:
    """Published by the walking stream every control tick: RobotState."""
    return f"{PREFIX}/{ns}/state"


def measured(ns: str) -> str:
    """Subscribed by the walking stream: RobotMeasurement (joint encoders, IMU) from the robot or `wbik sim`."""
    return f"{PREFIX}/{ns}/measured"


def sim_alive(ns: str) -> str:
    """Liveliness token of a running `wbik sim` (it subscribes joints and publishes measured)."""
    return f"{PREFIX}/{ns}/sim/alive"


# -- session configuration -----------------------------------------------------------------------
def session_config(mode: str, *, listen: list[str] | None = None,
                   connect: list[str] | None = None, config_file: str | None = None,
                   reconnect_max_ms: int = RECONNECT_MAX_MS,
                   max_message_bytes: int = MAX_MESSAGE_BYTES) -> zenoh.Config:
    """A Zenoh config for a wbik node: ``mode`` (router, peer, client), its endpoints, on top of
    ``config_file`` when given (the arguments override it).

    Without a config file multicast scouting is off (nothing leaves the machine unasked) and a
    node that is not a router listens only where ``listen`` says: nowhere by default (Zenoh's own
    default for a peer is every interface on a random port). A router listens on ``listen``, by
    default :data:`DEFAULT_ENDPOINT`.
    """
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif not config_file:
        conf.insert_json5("listen/endpoints", json.dumps([DEFAULT_ENDPOINT] if mode == "router" else []))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if reconnect_max_ms > 0:
            retry = {"period_init_ms": min(100, reconnect_max_ms),
                     "period_max_ms": reconnect_max_ms, "period_increase_factor": 2}
            conf.insert_json5("connect/retry", json.dumps(retry))
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if max_message_bytes > 0:
        conf.insert_json5("transport/link/rx/max_message_size", str(int(max_message_bytes)))
    return conf


def apply_credentials(conf: zenoh.Config, *, user: str | None = None, password: str | None = None,
                      tls_ca: str | None = None, tls_cert: str | None = None,
                      tls_key: str | None = None, mtls: bool | None = None) -> None:
    """Insert what a node presents to a secured router (in place): the CA its TLS links trust
    (``transport/link/tls/root_ca_certificate``), its own certificate and key for a router that
    demands one (mTLS: ``connect_certificate``, ``connect_private_key``, ``enable_mtls``), and its
    user name and password (``transport/auth/usrpwd/user``, ``password``). ``mtls`` (default: when a
    certificate is given) sets ``enable_mtls``."""
    if (user is None) != (password is None):
        raise ValueError("give both a user and a password, or neither")
    if (tls_cert is None) != (tls_key is None):
        raise ValueError("a TLS certificate needs its private key, and a key its certificate")
    if tls_cert is not None and tls_ca is None:
        raise ValueError("a TLS certificate needs the CA to verify the router with (tls_ca)")
    tls = {"root_ca_certificate": tls_ca, "connect_certificate": tls_cert, "connect_private_key": tls_key}
    for k, v in tls.items():
        if v is not None:
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(str(v)))
    if mtls if mtls is not None else tls_cert is not None:
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))


def client_config(connect: list[str] | None = None, config_file: str | None = None,
                  *, user: str | None = None, password: str | None = None,
                  tls_ca: str | None = None, tls_cert: str | None = None, tls_key: str | None = None) -> zenoh.Config:
    """A client-mode session that connects to ``connect`` (default: the local embedded router, unless
    ``config_file`` names the routers), with credentials for a secured router when given."""
    conf = session_config("client", connect=connect or ([] if config_file else [DEFAULT_ENDPOINT]),
                          config_file=config_file)
    apply_credentials(conf, user=user, password=password, tls_ca=tls_ca, tls_cert=tls_cert, tls_key=tls_key)
    return conf


# -- waiting for the next message ----------------------------------------------------------------
_POLLER = threading.Lock()  # held by the one thread of this process that is polling


def receive(handler, window_s: float):
    """The next item of a Zenoh channel ``handler``: polled with ``try_recv`` for ``window_s``
    seconds (if no other thread of the process is polling), then waited for with ``recv``. Raises
    what they raise once the channel is closed and empty (``zenoh.ZError``)."""
    if window_s > 0 and _POLLER.acquire(blocking=False):
        try:
            clock, try_recv, give_way = time.perf_counter, handler.try_recv, os.sched_yield
            t_end = clock() + window_s
            while True:
                item = try_recv()
                if item is not None:
                    return item
                if clock() >= t_end:
                    break
                give_way()
        finally:
            _POLLER.release()
    return handler.recv()


def polling() -> bool:
    """True while some thread of this process is busy-polling in :func:`receive`."""
    return _POLLER.locked()
