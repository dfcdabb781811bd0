"""A blocking client for ``wbik/<robot>/solve``.

While it waits for a reply the client polls for it for ``busy_wait_s`` (default 2 ms) before it
sleeps, as the service polls for requests: the calling thread stays on an awake, warm CPU, which
on a VM takes ~100 µs off a round trip whose solve lasts more than ~200 µs. Pass
``busy_wait_s=0`` to sleep at once (no CPU spent waiting).
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Mapping, Sequence

import zenoh

from wbik.v1 import common_pb2, solve_pb2

from . import protocol
from .protocol import receive


class WbikError(Exception):
    """The service answered with an ErrorReply."""

    def __init__(self, error: solve_pb2.ErrorReply):
        self.error = error
        self.code = solve_pb2.ErrorCode.Name(error.code)
        where = f" ({error.field})" if error.field else ""
        super().__init__(f"{self.code}{where}: {error.message}")


class ServiceUnavailable(WbikError):
    """No service answered within the timeout."""

    def __init__(self, key: str, timeout: float, elapsed: float | None = None):
        self.code = "UNAVAILABLE"
        self.error = None
        if elapsed is not None and elapsed < 0.5 * timeout:  # the query ended at once: nothing on the key took it
            text = (f"no wbik service answered on {key!r}: the query ended after {elapsed:.2f} s without a reply "
                    "(no service serves this namespace, or an access policy refused the query: `wbik serve "
                    "--acl-audit FILE` shows refusals)")
        else:
            text = f"no wbik service answered on {key!r} within {timeout:g} s (is `wbik serve` running and reachable?)"
        Exception.__init__(self, text)


def _vec3(v: Sequence[float]) -> common_pb2.Vec3:
    return common_pb2.Vec3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: Sequence[float]) -> common_pb2.Quaternion:
    return common_pb2.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def make_request(
    feet: Mapping[str, Sequence[float]] | None = None,
    base: tuple[Sequence[float], Sequence[float]] | None = None,
    seed: Sequence[float] | None = None,
    *,
    robot: str = "",
    request_id: str | None = None,
    weights: Mapping[str, float] | None = None,
    **options,
) -> solve_pb2.SolveRequest:
    """Build a SolveRequest. ``base`` is ``(position, quaternion xyzw)``; ``seed`` the joint positions."""
    req = solve_pb2.SolveRequest(request_id=request_id or f"{os.getpid()}-{next(_ids)}", robot=robot)
    req.client_stamp.FromNanoseconds(time.time_ns())
    for frame, pos in (feet or {}).items():
        req.feet.add(frame=frame, position=_vec3(pos), weight=(weights or {}).get(frame, 0.0))
    if base is not None:
        req.base.pose.position.CopyFrom(_vec3(base[0]))
        req.base.pose.orientation.CopyFrom(_quat(base[1]))
    if seed is not None:
        req.seed.joint_positions.extend(float(x) for x in seed)
    for k, v in options.items():
        if hasattr(v, "__iter__") and not isinstance(v, (str, bytes)):
            getattr(req.options, k).extend(float(x) for x in v)  # repeated fields (options.metric)
        else:
            setattr(req.options, k, v)
    return req


_ids = itertools.count(1)


DEFAULT_BUSY_WAIT_S = 0.002


class WbikClient:
    """``WbikClient("go1").solve(feet={...})`` → SolveReply; raises WbikError / ServiceUnavailable."""

    def __init__(self, robot: str = "go1", *, connect: list[str] | None = None, config_file: str | None = None,
                 session: zenoh.Session | None = None, timeout: float = 2.0, namespace: str | None = None,
                 busy_wait_s: float = DEFAULT_BUSY_WAIT_S, **credentials):
        """Connect to ``connect`` (default tcp/127.0.0.1:7447) or through ``config_file``, or use an
        open ``session``. ``credentials`` for a secured router: ``user``, ``password``, ``tls_ca``,
        ``tls_cert``, ``tls_key`` (see :func:`wbik_client.protocol.client_config`)."""
        self.robot = robot
        self.timeout = timeout
        self.busy_wait_s = max(0.0, float(busy_wait_s))  # poll for the reply this long before sleeping
        self.namespace = protocol.check_robot_name(namespace or robot)  # wbik/<namespace>/...: one per robot of a fleet
        self.key = protocol.solve(self.namespace)
        self._own = session is None
        self.session = session if session is not None else zenoh.open(
            protocol.client_config(connect, config_file, **credentials))

    def call(self, request: solve_pb2.SolveRequest, timeout: float | None = None) -> solve_pb2.SolveReply:
        timeout = self.timeout if timeout is None else timeout
        if not (isinstance(timeout, (int, float)) and 0 < timeout < float("inf")):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
        t0 = time.monotonic()
        replies = self.session.get(self.key, payload=request.SerializeToString(), timeout=timeout)
        try:
            reply = receive(replies, self.busy_wait_s)  # the first reply is the answer
        except zenoh.ZError:  # the get ended without a reply: no service matched the key
            raise ServiceUnavailable(self.key, timeout, time.monotonic() - t0) from None
        if reply.ok is not None:
            msg = solve_pb2.SolveReply()
            msg.ParseFromString(reply.ok.payload.to_bytes())
            return msg
        err = solve_pb2.ErrorReply()
        try:
            err.ParseFromString(reply.err.payload.to_bytes())
        except Exception:
            # not an ErrorReply: Zenoh's own error, e.g. b"Timeout" when a matching service did not answer in time
            err.code = 0
        if err.code == 0:
            raise ServiceUnavailable(self.key, timeout)
        raise WbikError(err)

    def solve(self, feet=None, base=None, seed=None, *, timeout: float | None = None, **kwargs) -> solve_pb2.SolveReply:
        return self.call(make_request(feet, base, seed, robot=self.robot, **kwargs), timeout)

    def wait_for_service(self, timeout: float = 5.0) -> bool:
        """Wait until a service instance's liveliness token is visible."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in self.session.liveliness().get(protocol.alive_any(self.namespace), timeout=0.5):
                if reply.ok is not None:
                    return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        if self._own:
            self.session.close()

    def __enter__(self) -> WbikClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
