"""``wbik sim`` on the network: joint setpoints in, measurements out (the Zenoh edge of the simulator).

:class:`SimNode` subscribes ``wbik/<ns>/joints`` (JointSetpoints), turns each into a
:class:`MotorCommand` by joint name (:func:`setpoints_to_command`), runs the :class:`Simulation`,
and publishes ``wbik/<ns>/measured`` (RobotMeasurement, :mod:`wbik.server.measurement_codec`). It
holds the liveliness token ``wbik/<ns>/sim/alive`` while it runs. Two modes:

* **real time** (default): a loop at ``rate`` Hz on the monotonic clock advances the physics by
  one period, applies the newest setpoints received (older ones are dropped: the robot only ever
  acts on the latest) and publishes a measurement each period; after a stall of the loop the
  physics catches up with the wall clock in one step (the motors holding the last command), so
  the simulated robot's clock stays the wall clock's, as a real robot's does;
* **lockstep**: every setpoint, in arrival order, is applied and the physics advances by its tick's
  duration, ``(tick − previous tick)/rate`` (one period for the first, a repeated tick, a restart
  of the tick count, or a gap above 100 ticks), then one measurement is published. The output is a
  function of the setpoints alone. A first measurement (time 0) is published at start and the
  latest one again after each second without setpoints, so a controller that starts later finds
  one (with the same ``sequence``, which a controller that has it ignores). Its measurements are
  published with Zenoh's blocking congestion control, so a burst of setpoints gets every answer
  (real time drops what a congested link cannot carry: the next period brings a newer one). A
  lockstep sender should publish its setpoints the same way.

With a ``link`` (:class:`~wbik.sim.link.LinkOptions`, real time only) the measurements leave as a
real robot's do: at a rate of their own, some dropped, some replaced by the previous one sent
again, each published after a latency with jitter by a thread of its own (so they overtake one
another when the jitter exceeds the period). Lockstep ignores it: it must be a function of the
setpoints alone.

A setpoint that cannot be used (undecodable, unknown or missing joints, lengths that do not match,
non-finite values, negative gains) is dropped, counted in ``rejected`` and logged; the loop goes on.
An exception inside the loop is a bug: it is logged with its traceback, the token is withdrawn,
``failed`` is set and the loop stops (``wbik sim`` then exits 1).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from wbik.core.motor import MotorCommand
from wbik.server.cpu_latency import CpuLatency
from wbik.server.measurement_codec import encode_measurement
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs

from .link import LinkOptions, MeasurementLink
from .recorder import TruthRecorder
from .simulation import Simulation

log = logging.getLogger("wbik.sim")

MAX_TICK_GAP = 100


class SetpointError(ValueError):
    pass


def setpoints_to_command(msg: stream_pb2.JointSetpoints, joint_names,
                         default_kp: float, default_kd: float) -> MotorCommand:
    """JointSetpoints → MotorCommand in ``joint_names`` order.

    Every joint must be named once (or ``joint_names`` empty: the positions are in that order);
    ``velocities``, ``torques``, ``kp``, ``kd`` have one value per joint or none (none: zero
    velocity, zero torque, the default gains).
    """
    n = len(joint_names)
    names = list(msg.joint_names)
    if names:
        index = {name: i for i, name in enumerate(joint_names)}
        order = []
        for name in names:
            if name not in index:
                raise SetpointError(f"unknown joint {name!r}")
            order.append(index[name])
        if len(set(order)) != len(order):
            raise SetpointError("a joint is named twice")
        if len(order) != n:
            missing = sorted(set(joint_names) - set(names))
            raise SetpointError(f"setpoints lack joints {missing}")
        order = np.array(order)
    else:
        order = np.arange(n)
    if len(msg.positions) != n:
        raise SetpointError(f"{len(msg.positions)} positions for {n} joints")

    def field(values, name: str, default: float) -> np.ndarray:
        if len(values) == 0:
            return np.full(n, default)
        if len(values) != n:
            raise SetpointError(f"{len(values)} {name} for {n} joints")
        out = np.empty(n)
        out[order] = values
        if not np.all(np.isfinite(out)):
            raise SetpointError(f"{name} are not finite")
        return out

    q = field(msg.positions, "positions", 0.0)
    cmd = MotorCommand(q, field(msg.velocities, "velocities", 0.0),
                       field(msg.kp, "kp", default_kp), field(msg.kd, "kd", default_kd),
                       field(msg.torques, "torques", 0.0))
    if (cmd.kp < 0).any() or (cmd.kd < 0).any():
        raise SetpointError("kp and kd must be ≥ 0")
    return cmd


@dataclass
class SimStats:
    setpoints: int = 0      # applied
    rejected: int = 0
    published: int = 0      # measurements
    overruns: int = 0       # real time: periods the loop missed (their physics ran in one step)
    last_error: str = ""


class SimNode:
    """Runs a :class:`Simulation` against the walking stream over ``session`` (see the module docstring)."""

    def __init__(self, sim: Simulation, session: zenoh.Session, namespace: str,
                 *, lockstep: bool = False, rate: float = 500.0,
                 viewer=None, duration: float | None = None, cpu_latency: CpuLatency | None = None,
                 link: LinkOptions | None = None, recorder: TruthRecorder | None = None):
        if not (math.isfinite(rate) and 1.0 <= rate <= 5000.0):
            raise ValueError(f"control rate must be in [1, 5000] Hz, got {rate!r}")
        self.sim = sim
        self.namespace = keyexprs.check_robot_name(namespace)
        self.lockstep = lockstep
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.viewer = viewer
        self.duration = duration
        self.cpu_latency = cpu_latency  # touched every real-time tick: the CPUs stay awake (server/cpu_latency.py)
        self.stats = SimStats()
        self.failed = threading.Event()
        self.finished = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._queue: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._physics = threading.Lock()  # held while the loop steps: truth() reads between steps
        self._sequence = 0
        self._last_tick: int | None = None
        self._last_measurement: bytes | None = None
        self._joint_names = list(sim.model.joint_names)
        self._feet = list(sim.model.feet)
        p = sim.model.params
        self._default_gains = (p.default_kp, p.default_kd)
        self.key_joints, self.key_measured = keyexprs.joints(self.namespace), keyexprs.measured(self.namespace)
        congestion = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(self.key_measured, congestion_control=congestion)
        self._sub = session.declare_subscriber(self.key_joints, self._on_joints)
        self._token = session.liveliness().declare_token(keyexprs.sim_alive(self.namespace))
        self.recorder = recorder
        self.link: MeasurementLink[bytes] | None = None
        self._link_wake = threading.Condition()
        self._link_thread: threading.Thread | None = None
        if link is not None and link.degraded and not lockstep:
            self.link = MeasurementLink(link)
            self._link_thread = threading.Thread(target=self._deliver, name=f"wbik-sim-link-{self.namespace}",
                                                 daemon=True)
            self._link_thread.start()
        self._thread = threading.Thread(target=self._run, name=f"wbik-sim-{self.namespace}", daemon=True)
        self._thread.start()

    # -- Zenoh thread: hand the bytes over, nothing else ---------------------------------------
    def _on_joints(self, sample: zenoh.Sample) -> None:
        self._queue.put(sample.payload.to_bytes())

    def _reject(self, err: Exception) -> None:
        with self._lock:
            self.stats.rejected += 1
            self.stats.last_error = str(err)
        log.warning("rejected setpoints: %s", err)

    def _decode(self, payload: bytes) -> tuple[MotorCommand, int, float] | None:
        msg = stream_pb2.JointSetpoints()
        try:
            msg.ParseFromString(payload)
            return setpoints_to_command(msg, self._joint_names, *self._default_gains), int(msg.tick), float(msg.dt)
        except SetpointError as err:
            self._reject(err)
        except Exception as err:  # protobuf's DecodeError and friends: the payload is not JointSetpoints
            self._reject(SetpointError(f"payload ({len(payload)} bytes) is not a wbik.v1.JointSetpoints: {err}"))
        return None

    def _publish(self) -> None:
        if self.recorder is not None:
            self.recorder.record(self.sim)
        link = self.link
        if link is not None and not link.wants(self.sim.time):
            return  # the robot measures at a rate of its own
        self._sequence += 1
        data = encode_measurement(self.sim.measure(), self._joint_names, self._feet, self._sequence).SerializeToString()
        self._last_measurement = data
        if link is None:
            self._pub.put(data)
            self.stats.published += 1
            return
        with self._link_wake:
            link.send(data, time.monotonic())
            self._link_wake.notify()

    def _deliver(self) -> None:
        """The link's thread: each measurement published at its arrival time (see the module docstring)."""
        link = self.link
        assert link is not None
        try:
            while not self._stop.is_set():
                with self._link_wake:
                    wait = link.next_due() - time.monotonic()
                    if wait > 0:
                        self._link_wake.wait(min(wait, 0.05))
                    ready = link.due(time.monotonic())
                for data in ready:
                    self._pub.put(data)
                    self.stats.published += 1
        except BaseException as exc:  # a dead link is a dead robot: say so, as the loop's own failures
            self.error = exc
            log.exception("the measurement link failed")
            self.failed.set()
            self._stop.set()

    # -- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            (self._run_lockstep if self.lockstep else self._run_realtime)()
        except BaseException as exc:
            self.error = exc
            log.exception("the simulation loop failed")
            try:
                self._token.undeclare()
            except Exception:
                pass
            self.failed.set()
        finally:
            self.finished.set()

    def _done(self) -> bool:
        if self._stop.is_set() or (self.viewer is not None and not self.viewer.is_running()):
            return True
        return self.duration is not None and self.sim.time >= self.duration - 1e-9

    def _tick_dt(self, tick: int, dt: float = 0.0) -> float:
        """How far the physics advances for a setpoint: its ``dt`` (the time its tick advanced the
        controller, missed ticks included), else the tick numbers' gap times the period."""
        last, self._last_tick = self._last_tick, tick
        if 0.0 < dt <= MAX_TICK_GAP * self.period:
            return dt
        if last is None or not 0 < tick - last <= MAX_TICK_GAP:
            return self.period
        return (tick - last) * self.period

    def _run_lockstep(self) -> None:
        self._publish()
        idle_since = time.monotonic()
        while not self._done():
            try:
                payload = self._queue.get(timeout=0.05)
            except queue.Empty:
                if time.monotonic() - idle_since > 1.0 and self._last_measurement is not None:
                    self._pub.put(self._last_measurement)
                    idle_since = time.monotonic()
                self._show()
                continue
            idle_since = time.monotonic()
            decoded = self._decode(payload)
            if decoded is None:
                continue
            cmd, tick, dt = decoded
            self.sim.command(cmd)
            self.stats.setpoints += 1
            with self._physics:
                self.sim.step(self._tick_dt(tick, dt))
            self._publish()
            self._show()

    def _run_realtime(self) -> None:
        period = self.period
        t0 = time.monotonic()
        k = 0
        while not self._done():
            if self.cpu_latency is not None:
                self.cpu_latency.touch()
            latest = None
            while True:
                try:
                    latest = self._queue.get_nowait()
                except queue.Empty:
                    break
            if latest is not None:
                decoded = self._decode(latest)
                if decoded is not None:
                    self.sim.command(decoded[0])
                    self.stats.setpoints += 1
            # the physics keeps the wall clock: one period, or all the periods a stall of this loop missed (the
            # motors hold the last command meanwhile, as a robot's do when its controller is late)
            behind = int((time.monotonic() - t0) / period) - k
            steps = max(1, behind)
            self.stats.overruns += steps - 1
            with self._physics:
                self.sim.step(steps * period)
            k += steps
            self._publish()
            self._show()
            due = t0 + k * period
            now = time.monotonic()
            if now < due:
                time.sleep(due - now)

    def truth(self):
        """The simulated robot's truth (:meth:`Simulation.truth`) read between two physics steps: from
        another thread than the node's, ``sim.truth()`` would read MuJoCo's data while a step writes it."""
        with self._physics:
            return self.sim.truth()

    def _show(self) -> None:
        if self.viewer is not None:
            self.viewer.sync(self.sim)

    # -- lifecycle -----------------------------------------------------------------------------
    def wait(self, timeout: float | None = None) -> bool:
        """Until the loop ends (duration reached, viewer closed, failure or close); True if it ended."""
        return self.finished.wait(timeout)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self._link_thread is not None:
            with self._link_wake:
                self._link_wake.notify()
            self._link_thread.join(timeout=5.0)
        if self.recorder is not None:
            self.recorder.close()
        for h in (self._sub, self._pub, self._token):
            try:
                h.undeclare()
            except Exception:
                pass
        if self.viewer is not None:
            self.viewer.close()

    def __enter__(self) -> SimNode:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
