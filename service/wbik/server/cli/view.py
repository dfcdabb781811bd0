"""``wbik view``: the robot walking, live in the browser (meshcat, served on 127.0.0.1 by default).

Subscribes ``wbik/<ns>/joints`` and ``wbik/<ns>/state``; at ``--fps`` frames per second it shows the
configuration (base pose target from the state, joint setpoints), the foot targets (green: contact,
orange: swing) and the terrain named in the state. The robot is drawn with its URDF meshes from
example-robot-data, or as a stick figure when they cannot be loaded (``--sticks`` forces it).
meshcat's server (its web page and websocket, and the ZeroMQ socket the drawing commands go
through) runs on a thread of this process: the page on ``--host`` (default 127.0.0.1) and
``--port`` (default 7000), the ZeroMQ socket on 127.0.0.1 only, at ``--zmq-port`` (default 0: a
free port the system picks, so other viewers on the machine never collide with it). No network
beyond loopback unless asked, and no server process left behind whatever signal ends the viewer.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import queue
import signal
import sys
import threading
import time

import numpy as np

from wbik.core import Robot, load_robot
from wbik.core.robot import package_dirs
from wbik.v1 import stream_pb2


def configuration(robot: Robot, state: stream_pb2.RobotState, joints: stream_pb2.JointSetpoints | None) -> np.ndarray:
    """The configuration q (nq) a RobotState and JointSetpoints describe (joints by name when given)."""
    q = robot.q_stand.copy()
    p, o = state.base.position, state.base.orientation
    q[0:3] = (p.x, p.y, p.z)
    quat = np.array([o.x, o.y, o.z, o.w])
    q[3:7] = quat / np.linalg.norm(quat) if np.linalg.norm(quat) > 0 else (0, 0, 0, 1)
    if joints is not None and len(joints.positions) == robot.n_joints:
        if joints.joint_names:
            for name, v in zip(joints.joint_names, joints.positions):
                if name in robot.joint_names:
                    q[robot.idx_q[robot.joint_names.index(name)]] = v
        else:
            q[robot.idx_q] = joints.positions
    return q


def stick_segments(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Line segments (2k × 3, pairs of points) from each joint to its child and from the last to the foot."""
    import pinocchio as pin

    m = robot.model
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    pts = []
    for jid in range(2, m.njoints):
        parent = m.parents[jid]
        pts += [data.oMi[parent].translation, data.oMi[jid].translation]
    for f in robot.feet:
        fr = m.frames[robot.frame_id(f)]
        pts += [data.oMi[fr.parentJoint].translation, data.oMf[robot.frame_id(f)].translation]
    return np.array(pts)


def terrain_mesh(spec: str, center=(0.0, 0.0), size: float = 6.0, n: int = 61):
    """Vertices and triangles of the terrain named by ``spec`` over a square around ``center``."""
    from wbik.core.walking import terrain_from_spec

    t = terrain_from_spec(spec)
    xs = np.linspace(center[0] - size / 2, center[0] + size / 2, n)
    ys = np.linspace(center[1] - size / 2, center[1] + size / 2, n)
    verts = np.array([[x, y, t.height(x, y)] for y in ys for x in xs])
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [[a, a + 1, a + n], [a + 1, a + n + 1, a + n]]
    return verts, np.array(tris, dtype=np.uint32)


class MeshcatServer:
    """meshcat's web and ZeroMQ server on a daemon thread of this process, its page and websocket on
    ``host:port`` and its ZeroMQ socket on 127.0.0.1:``zmq_port`` (0: a free port the system picks;
    meshcat's own default, the first free port from 6000 on ``host``, printed a line for each one taken)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 7000, timeout: float = 10.0, zmq_port: int = 0):
        self.host, self.port, self.zmq_port = host, port, zmq_port
        self._ready: queue.Queue = queue.Queue()
        self._loop = None
        self._thread = threading.Thread(target=self._run, name="wbik-view-meshcat", daemon=True)
        self._thread.start()
        try:
            outcome = self._ready.get(timeout=timeout)
        except queue.Empty:
            raise RuntimeError(f"meshcat's server did not start within {timeout:g} s") from None
        if isinstance(outcome, BaseException):
            raise outcome
        self.zmq_url, self.web_url = outcome

    def _run(self) -> None:
        import zmq
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        host, port = self.host, self.port
        zmq_url = f"tcp://127.0.0.1:{self.zmq_port or '*'}"

        class Bridge(ZMQWebSocketBridge):
            def make_app(self):  # bind the page and the websocket to ``host`` only (meshcat binds every interface)
                app = super().make_app()
                listen = app.listen
                app.listen = lambda p, **kw: listen(p, address=host, **kw)
                return app

            def setup_zmq(self, url):  # the address ZeroMQ really bound (``*``: the port it picked)
                sock, stream, _ = super().setup_zmq(url)
                return sock, stream, sock.getsockopt(zmq.LAST_ENDPOINT).decode()

        try:
            asyncio.set_event_loop(asyncio.new_event_loop())
            bridge = Bridge(zmq_url=zmq_url, host=host, port=port)
        except BaseException as exc:  # the port is taken, the address is not ours, ...
            self._ready.put(exc)
            return
        self._loop = bridge.ioloop
        self._ready.put((bridge.zmq_url, bridge.web_url))
        bridge.run()

    def stop(self) -> None:
        if self._loop is not None:
            self._loop.add_callback(self._loop.stop)
            self._thread.join(timeout=5)


class LiveView:
    def __init__(self, robot: Robot, *, sticks: bool = False, zmq_url: str | None = None):
        import meshcat
        import meshcat.geometry as g

        self.robot = robot
        self.g = g
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL; `wbik view` says it in its own line
            self.vis = meshcat.Visualizer(zmq_url=zmq_url) if zmq_url else meshcat.Visualizer()
        self.pin_viz = None
        if not sticks:
            try:
                self.pin_viz = self._mesh_viewer()
            except Exception as exc:  # meshes missing or unreadable: draw sticks
                print(f"wbik view: meshes unavailable ({exc}); drawing a stick figure", file=sys.stderr)
        self._terrain = None
        for i, _ in enumerate(robot.feet):
            self.vis["targets"][str(i)].set_object(g.Sphere(0.015), g.MeshLambertMaterial(color=0x22AA22))

    def _mesh_viewer(self):
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        if self.robot.urdf_path is None:
            raise FileNotFoundError(f"{self.robot.name} has no URDF")
        model, collision, visual = pin.buildModelsFromUrdf(str(self.robot.urdf_path),
                                                           package_dirs(self.robot.urdf_path),
                                                           pin.JointModelFreeFlyer())
        viz = MeshcatVisualizer(model, collision, visual)
        viz.initViewer(viewer=self.vis)
        viz.loadViewerModel(rootNodeName="robot")
        return viz

    @property
    def url(self) -> str:
        return self.vis.url()

    def show(self, state: stream_pb2.RobotState, joints: stream_pb2.JointSetpoints | None) -> None:
        g = self.g
        q = configuration(self.robot, state, joints)
        if self.pin_viz is not None:
            self.pin_viz.display(q)
        else:
            seg = stick_segments(self.robot, q)
            self.vis["robot"].set_object(g.LineSegments(g.PointsGeometry(seg.T),
                                                        g.LineBasicMaterial(color=0x3355FF, linewidth=4)))
        for i, f in enumerate(state.feet):
            T = np.eye(4)
            T[:3, 3] = (f.target.x, f.target.y, f.target.z)
            node = self.vis["targets"][str(i)]
            node.set_transform(T)
        if state.terrain and state.terrain != "flat" and self._terrain != state.terrain:
            verts, tris = terrain_mesh(state.terrain)
            self.vis["terrain"].set_object(g.TriangularMeshGeometry(verts, tris),
                                           g.MeshLambertMaterial(color=0x998877, opacity=0.8))
            self._terrain = state.terrain


def _stop_on(*signals_) -> None:
    """Turn each signal into KeyboardInterrupt, so the viewer's cleanup runs whatever ends it."""
    def stop(signum, frame):
        raise KeyboardInterrupt
    for sig in signals_:
        signal.signal(sig, stop)


def cmd_view(args) -> int:
    import zmq

    from wbik.core import robot_names

    from wbik_client import protocol
    from wbik_client.cli_support import CliError, Exit, open_session

    if not (args.fps > 0):
        raise CliError(f"--fps must be positive, got {args.fps:g}")
    if not 0 <= args.zmq_port <= 65535:
        raise CliError(f"--zmq-port must be a port number, 0 to 65535, got {args.zmq_port}")
    try:
        robot = load_robot(args.robot)
    except KeyError:
        raise CliError(
            f"unknown robot {args.robot!r}: use one of {', '.join(robot_names())} or a path to a .urdf file") from None
    try:
        ns = protocol.check_robot_name(args.namespace or robot.name)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    latest: dict[str, object] = {}
    lock = threading.Lock()

    def keep(kind, cls):
        def on(sample):
            m = cls()
            m.ParseFromString(sample.payload.to_bytes())
            with lock:
                latest[kind] = m
        return on

    _stop_on(signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    session = open_session(args)
    server = None
    try:
        try:
            server = MeshcatServer(args.host, args.port, zmq_port=args.zmq_port)
        except OSError as exc:
            raise CliError(f"cannot serve the viewer on {args.host}:{args.port} ({exc.strerror or exc}): pick another "
                           "with --port or --host") from None
        except zmq.ZMQError as exc:
            raise CliError(f"cannot bind the viewer's drawing socket on 127.0.0.1:{args.zmq_port} ({exc}): pick "
                           "another with --zmq-port (0: any free port)") from None
        view = LiveView(robot, sticks=args.sticks, zmq_url=server.zmq_url)
        print(f"wbik view: open {view.url} in a browser (Ctrl-C to stop)", flush=True)
        if args.open:
            view.vis.open()
        # Held for the loop's life (session.close() undeclares them).
        _subscribers = [session.declare_subscriber(protocol.state(ns), keep("state", stream_pb2.RobotState)),
                        session.declare_subscriber(protocol.joints(ns), keep("joints", stream_pb2.JointSetpoints))]
        shown = None
        while True:
            with lock:
                state, joints = latest.get("state"), latest.get("joints")
            if state is not None and state is not shown:
                view.show(state, joints)
                shown = state
            time.sleep(1.0 / args.fps)
    except KeyboardInterrupt:
        return Exit.OK
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        if server is not None:
            server.stop()
        session.close()


def add_parser(sub) -> None:
    from wbik_client.cli_support import session_args

    p = sub.add_parser("view", help="watch the robot walk, live in the browser (meshcat on 127.0.0.1:7000)")
    p.add_argument("--robot", default="go1")
    p.add_argument("--namespace", help="wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--sticks", action="store_true", help="draw a stick figure instead of the meshes")
    p.add_argument("--open", action="store_true", help="open the viewer page in the default browser")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the viewer page is served on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=7000, help="port of the viewer page (default 7000)")
    p.add_argument("--zmq-port", type=int, default=0, metavar="PORT",
                   help="port of meshcat's drawing socket, always on 127.0.0.1 (default 0: a free port the system "
                        "picks)")
    session_args(p)
    p.set_defaults(func=cmd_view)
