"""One owner per robot: a ``wbik serve`` that finds another live service on its namespace does not start, unless
it takes over.

Every service instance holds the liveliness token ``wbik/<ns>/alive/<instance>`` (its solve worker)
and, while its loop ticks, ``wbik/<ns>/alive/<instance>/stream``. Before its solve worker declares
its own, :func:`claim` asks the network which tokens of other instances are live on the namespace:

* none: the service starts;
* some, without ``take_over``: :class:`OwnerConflict`, and ``wbik serve`` says so in one line
  (exit 2): two services would stream two interleaved setpoint streams to one robot;
* some, with ``take_over`` (``wbik serve --take-over``): it declares ``wbik/<ns>/takeover/<instance>``
  and waits (at most ``TAKE_OVER_WAIT_S``) until every token of the others is gone, so its own
  stream starts only after theirs stopped: no overlap by construction, a gap instead (measured in
  tests/test_ownership.py).

Every worker of a running service watches ``wbik/<ns>/takeover/*`` (:func:`watch`): a token of
another instance there means it has been taken over. Its loop stops at once, it withdraws its
tokens, and ``wbik serve`` ends with one line and exit code 5.
"""

from __future__ import annotations

import time

import zenoh

from wbik_client import protocol

TAKE_OVER_WAIT_S = 10.0  # how long a service taking over waits for the displaced one's tokens to go
QUERY_S = 1.0            # a liveliness query's timeout (the routers answer at once with what they know)
REACH_S = 5.0            # how long a service joining routers waits for one before it asks


class OwnerConflict(RuntimeError):
    """Another service is live on the namespace (and was not, or could not be, taken over)."""


class Unchecked(RuntimeError):
    """No router was reached to ask whether another service is live on the namespace."""


def live_instances(session: zenoh.Session, ns: str, own: str) -> set[str]:
    """Instances other than ``own`` with a liveliness token under ``wbik/<ns>/alive/``."""
    prefix = protocol.namespace(ns) + "/alive/"
    found = set()
    for reply in session.liveliness().get(protocol.alive_all(ns), timeout=QUERY_S):
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            instance = key[len(prefix):].split("/", 1)[0] if key.startswith(prefix) else ""
            if instance and instance != own:
                found.add(instance)
    return found


def reached(session: zenoh.Session, timeout: float = REACH_S) -> bool:
    """Until the session has joined a router or a peer (a session joining one returns from
    ``zenoh.open`` before it is connected), at most ``timeout`` s; whether it has."""
    deadline = time.monotonic() + timeout
    while True:
        if any(True for _ in session.info.routers_zid()) or any(True for _ in session.info.peers_zid()):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)


def claim(session: zenoh.Session, ns: str, instance: str, take_over: bool, wait_s: float = TAKE_OVER_WAIT_S,
          joins: bool = True):
    """Make ``instance`` the only service on ``ns`` (see the module's docstring); returns the take-over
    token to hold for the service's life (None when nobody had to give way), or raises OwnerConflict.
    ``joins``: the session joins routers (``--connect``): they are waited for (``REACH_S``) before
    asking, since the others are there; when none is reached by then, :class:`Unchecked` (the
    service may start, and says that it could not check)."""
    if joins and not reached(session):
        raise Unchecked(f"no router reached within {REACH_S:g} s")
    others = live_instances(session, ns, instance)
    if not others:
        return None
    names = ", ".join(sorted(others))
    if not take_over:
        raise OwnerConflict(f"another wbik service is live on {protocol.namespace(ns)} (instance {names}): one owner "
                            "per robot, or it would get two setpoint streams; stop that one, or take over with "
                            "--take-over")
    token = session.liveliness().declare_token(protocol.takeover(ns, instance))
    deadline = time.monotonic() + wait_s
    while others and time.monotonic() < deadline:
        time.sleep(0.02)
        others = live_instances(session, ns, instance)
    if others:
        token.undeclare()
        raise OwnerConflict(f"the wbik service on {protocol.namespace(ns)} (instance {', '.join(sorted(others))}) "
                            f"did not give way within {wait_s:g} s of --take-over (an older wbik, or hung?): stop it")
    return token


def watch(session: zenoh.Session, ns: str, instance: str, on_displaced):
    """Call ``on_displaced(other_instance)`` (on Zenoh's thread) when another instance takes ``ns``
    over; returns the liveliness subscriber to hold."""
    prefix = protocol.namespace(ns) + "/takeover/"

    def on_token(sample) -> None:
        other = str(sample.key_expr)[len(prefix):]
        if sample.kind == zenoh.SampleKind.PUT and other and other != instance:
            on_displaced(other)

    return session.liveliness().declare_subscriber(protocol.takeover_any(ns), on_token)
