"""Small helpers shared by the tests (subscribers that collect, polling with a deadline, the QP written out)."""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from pathlib import Path


class Collector:
    """Subscribes ``key`` on ``session`` and keeps every sample decoded as ``cls``, thread-safely."""

    def __init__(self, session, key, cls):
        self.items, self.cls, self.lock = [], cls, threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        m = self.cls()
        m.ParseFromString(sample.payload.to_bytes())
        with self.lock:
            self.items.append(m)

    def snapshot(self):
        with self.lock:
            return list(self.items)

    def count(self):
        with self.lock:
            return len(self.items)

    def latest(self):
        with self.lock:
            return self.items[-1] if self.items else None

    def wait(self, pred, timeout):
        """The first latest message that satisfies ``pred`` within ``timeout`` seconds, or None."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.latest()
            if m is not None and pred(m):
                return m
            time.sleep(0.01)
        return None


def wait_until(pred, timeout=5.0, interval=0.02) -> bool:
    """Poll ``pred`` until it is true or ``timeout`` seconds pass; returns its last truth."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(interval)
    return bool(pred())


def method_step(method, config, tasks, limits, options=None):
    """One step of IK method ``method`` at ``config``: a fresh solver on these tasks and limits,
    with ``options`` (an IKOptions) for the method's parameters."""
    from wbik.core import IKSolver
    from wbik.core.methods import make_method
    from wbik.core.problem import IKOptions

    options = options or IKOptions()
    chosen = method if method == "qp" else make_method(method, options)
    solver = IKSolver(config.robot, tasks, limits, method=chosen, damping=options.damping, backend=options.backend)
    return solver.direction(config.q)


def written_out_qp(config, tasks, limits, damping):
    """The QP from its definition, task by task, from each task's own error, Jacobian and current
    values: P = Σ JᵀW²J + λI, c = −Σ JᵀW²e* with e* = gain·e + feedforward, hard rows, limits."""
    import numpy as np

    from wbik.core.qp import QP

    nv = config.robot.nv
    P, c = damping * np.eye(nv), np.zeros(nv)
    A, b = [], []
    for t in tasks:
        J, e = np.asarray(t.jacobian(config)), np.array(t.error(config), dtype=float)
        e = t.gain * e
        if t.feedforward is not None:
            e[: len(t.feedforward)] += t.feedforward
        if t.hard:
            A.append(J)
            b.append(e)
            continue
        w2 = np.broadcast_to(t.weight, e.shape) ** 2
        P += J.T @ (w2[:, None] * J)
        c -= J.T @ (w2 * e)
    lb, ub = np.full(nv, -np.inf), np.full(nv, np.inf)
    G, h = [], []
    for lim in limits:
        lower, upper = lim.bounds(config)
        lb, ub = np.maximum(lb, lower), np.minimum(ub, upper)
        rows = lim.inequality(config)
        if rows is not None:
            G.append(rows[0])
            h.append(rows[1])
    return QP(P, c, np.vstack(A) if A else None, np.concatenate(b) if b else None, lb, ub,
              np.vstack(G) if G else None, np.concatenate(h) if h else None)


def assert_same_qp(got, ref):
    """P and c to 1e-12 of their scale, the box exactly, the rows to 1e-12."""
    import numpy as np

    scale = np.abs(ref.P).max()
    assert np.allclose(got.P, ref.P, rtol=0, atol=1e-12 * scale)
    assert np.allclose(got.c, ref.c, rtol=0, atol=1e-12 * max(1.0, np.abs(ref.c).max()))
    assert np.array_equal(got.lb, ref.lb) and np.array_equal(got.ub, ref.ub)
    for a, r in ((got.A, ref.A), (got.b, ref.b), (got.G, ref.G), (got.h, ref.h)):
        assert (a is None) == (r is None)
        if a is not None:
            assert np.allclose(a, r, rtol=0, atol=1e-12)


def cost_of(robot, tasks):
    """q ↦ ½ Σ ‖W e(q)‖² over ``tasks``, from each task's own error (independent of the QP builder)."""
    import numpy as np

    from wbik.core import Configuration

    data = robot.model.createData()

    def cost(q) -> float:
        c = Configuration(robot, q, data)
        total = 0.0
        for t in tasks:
            e = np.asarray(t.error(c))
            we = e * np.broadcast_to(t.weight, e.shape)
            total += 0.5 * float(we @ we)
        return total

    return cost


# -- the README, as a user reads it --------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The real `wbik` command of this environment, and an environment whose PATH finds it first.
WBIK = str(Path(sys.executable).with_name("wbik"))
USER_ENV = {**os.environ, "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}


DOCS = ROOT / "docs"
REFERENCE = DOCS / "reference.md"


def readme_block_after(marker: str, doc: Path = README) -> str:
    """The first fenced block of the README (or of ``doc``) after the first occurrence of ``marker``."""
    text = doc.read_text()
    start = text.index(marker)
    m = re.compile(r"^```[\w-]*\n(.*?)^```", re.S | re.M).search(text, start)
    assert m is not None, f"{doc.name} has no fenced block after {marker!r}"
    return m.group(1)


def shell_lines(block: str) -> list[str]:
    """The commands of a shell block: continuation lines joined, comments and blank lines dropped."""
    joined = block.replace("\\\n", " ")
    return [line.strip() for line in joined.splitlines() if line.strip() and not line.strip().startswith("#")]


def solve_soon(client, timeout: float = 15.0):
    """A stance solve through ``client``, retried until a (re)started service answers."""
    from wbik_client.client import WbikError

    deadline = time.monotonic() + timeout
    while True:
        try:
            return client.solve(feet={"FL_foot": [0.2, 0.15, 0.0]}, timeout=1.0)
        except WbikError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


class CommandSender:
    """Publishes one BaseCommand (fields as given) on wbik/<ns>/cmd/base every ``period`` seconds from a thread,
    numbered, until closed; ``set(**fields)`` changes it. A context manager."""

    def __init__(self, session, namespace: str = "go1", period: float = 0.02, **fields):
        from wbik.v1 import stream_pb2

        self._cls, self.fields, self.period = stream_pb2.BaseCommand, dict(fields), period
        self._pub = session.declare_publisher(f"wbik/{namespace}/cmd/base")
        self._stop = threading.Event()
        self.sent = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def set(self, **fields) -> None:
        self.fields = dict(fields)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sent += 1
            self._pub.put(self._cls(sequence=self.sent, **self.fields).SerializeToString())
            self._stop.wait(self.period)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def __enter__(self) -> CommandSender:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def corner_forces(robot, ff, q, contacts, contact_forces):
    """The feedforward's per-corner contact forces (``info.contact_forces``, world axes) at
    configuration ``q`` as pinocchio external forces (one per joint, in the joints' frames), for
    ``pin.rnea(..., fext)``. Checks that no corner pulls."""
    import numpy as np
    import pinocchio as pin

    m, d = robot.model, robot.model.createData()
    pin.framesForwardKinematics(m, d, q)
    fext = pin.StdVec_Force()
    for _ in range(m.njoints):
        fext.append(pin.Force.Zero())
    k = 0
    for i, down in enumerate(contacts):
        if not down:
            continue
        fid = robot.frame_id(robot.feet[i])
        jid = m.frames[fid].parentJoint
        for corner in ff.points[i]:
            f = contact_forces[k]
            k += 1
            assert f[2] >= -1e-9, f"corner {k} pulls: {f}"
            p = d.oMf[fid].act(corner)
            fext[jid] += d.oMi[jid].actInv(pin.Force(f, np.cross(p, f)))
    return fext
