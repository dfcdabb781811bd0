"""A walk in Foxglove: the stream's log carries /tf and /joint_states of the plan (``plan/…``) and of
the measured robot (``measured/…``), derived by the log writer, and `wbik plot` draws commanded
against achieved velocity and plan against estimate.

Closed loop: ``wbik serve`` as users start it (stream worker and log writer processes), a simulated
Go1 (``wbik.sim.SimNode`` in real time, as ``wbik sim`` runs by default) and a client trotting at
0.3 m/s; the MCAP file is read back. Open loop: a service with no robot measuring anything."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import zenoh
from hypothesis import assume, given, settings, strategies as st
from PIL import Image

from conftest import free_port
from helpers import Collector
from test_faults_process import start_serve, stop
from wbik.core import load_robot
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.cli.plot import heading_velocity, read_walk, running_mean, yaw_of
from wbik.server.mcaplog.reading import decode_all, read_log
from wbik.server.mcaplog.visuals import TfEncoder, link_tree
from wbik.server.mcaplog.walk_visuals import MEASURED, PLAN, WalkVisuals
from wbik.server.stream import StreamOptions
from wbik.server.zenoh_config import ZenohOptions
from wbik.sim import Simulation
from wbik.sim.node import SimNode
from wbik.v1 import stream_pb2

from wbik_client import cli, protocol as keyexprs
from wbik_client.protocol import client_config

ROBOT = load_robot("go1")
LINKS = {f.name for f in ROBOT.model.frames if f.type == pin.FrameType.BODY}
CHECKED = ("trunk", "FL_foot", "RR_calf", "FR_thigh_rotor", "RL_hip")
WALK_RATE = 40.0  # --log-walk-visual-rate of the closed-loop run


def _trot(session: zenoh.Session, seconds: float, vx: float = 0.3) -> None:
    pub = session.declare_publisher(keyexprs.cmd_base("go1"))
    t_end, seq = time.monotonic() + seconds, 0
    while time.monotonic() < t_end:
        seq += 1
        pub.put(stream_pb2.BaseCommand(sequence=seq, vx=vx, gait="trot").SerializeToString())
        time.sleep(0.05)
    pub.undeclare()


@pytest.fixture(scope="module")
def closed_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 s of closed-loop trotting through `wbik serve`; the path of its log."""
    tmp = tmp_path_factory.mktemp("closed")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_serve(endpoint, tmp / "logs", "--log-walk-visual-rate", str(WALK_RATE))
    sim_session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    client = zenoh.open(client_config([endpoint]))
    try:
        states = Collector(client, keyexprs.state("go1"), stream_pb2.RobotState)
        with SimNode(Simulation.for_robot("go1"), sim_session, "go1", rate=500.0):
            closed = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 30.0)
            assert closed is not None, f"never closed the loop: {states.latest()}"
            _trot(client, 3.0)
        states.sub.undeclare()
    finally:
        client.close()
        sim_session.close()
        stop(proc)
    (path,) = (tmp / "logs").glob("*.mcap")
    return path


@pytest.fixture(scope="module")
def module_router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(ZenohOptions(mode="router", listen=[endpoint]).to_config())
    yield endpoint
    session.close()


@pytest.fixture(scope="module")
def open_log(module_router: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1.5 s of open-loop trotting (nothing measured) through a service with its writer process."""
    path = tmp_path_factory.mktemp("open") / "open.mcap"
    opts = AppOptions(zenoh=ZenohOptions(mode="peer", connect=[module_router]), log_path=str(path),
                      stream=StreamOptions())
    app = ServiceApp(opts)
    client = zenoh.open(client_config([module_router]))
    try:
        states = Collector(client, keyexprs.state("go1"), stream_pb2.RobotState)
        assert states.wait(lambda m: True, 30.0) is not None
        _trot(client, 1.5)
    finally:
        client.close()
        app.close()
    return path


def _messages(path: Path) -> list:
    """Every message in file order (the order the writer received them), decoded: (LogMessage, message)."""
    return list(decode_all(read_log(path)))


def _compose(tfs: Any, frame: str, prefix: str) -> pin.SE3:
    """world → prefix+frame along the parent links of one FrameTransforms message (only ``prefix``'s entries)."""
    by_child = {t.child_frame_id: t for t in tfs.transforms if t.child_frame_id.startswith(prefix)}
    T = pin.SE3.Identity()
    name = prefix + frame
    while name != "world":
        t = by_child[name]
        q = t.rotation
        p = t.translation
        T = pin.SE3(pin.Quaternion(q.w, q.x, q.y, q.z).matrix(), np.array([p.x, p.y, p.z])) * T
        name = t.parent_frame_id
    return T


def _fk(pose: Any, joint_names: Sequence[str], positions: Sequence[float]) -> pin.Data:
    """Forward kinematics (pinocchio) of the robot at ``pose`` with joints given by name."""
    by_name = dict(zip(joint_names, positions)) if joint_names else dict(zip(ROBOT.joint_names, positions))
    o = pose.orientation
    quat = np.array([o.x, o.y, o.z, o.w])
    q = ROBOT.make_q([pose.position.x, pose.position.y, pose.position.z], quat / np.linalg.norm(quat),
                     np.array([by_name[n] for n in ROBOT.joint_names]))
    data = ROBOT.model.createData()
    pin.framesForwardKinematics(ROBOT.model, data, q)
    return data


def _updates(path: Path) -> list[tuple]:
    """Per walking /tf update (file order): (log time, tf, joint_states, the state at that log time,
    the setpoints of that tick, the newest measurement logged at or before it, or None)."""
    state_at, joints_at, measured, out = {}, {}, [], []
    js_at = {}
    msgs = _messages(path)
    for m, d in msgs:
        if m.topic == "/joint_states":
            js_at[m.log_time] = d
    for m, d in msgs:
        if m.topic == "/wbik/go1/state":
            # the newest measurement by log time among those the writer had received before this state
            older = [x for x in measured if x[0] <= m.log_time]
            state_at[m.log_time] = (d, max(older, key=lambda x: x[0])[1] if older else None)
        elif m.topic == "/wbik/go1/joints":
            joints_at[m.log_time] = d
        elif m.topic == "/wbik/go1/measured":
            measured.append((m.log_time, d))
        elif m.topic == "/tf" and any(t.child_frame_id.startswith(PLAN) for t in d.transforms):
            state, meas = state_at[m.log_time]
            out.append((m.log_time, d, js_at[m.log_time], state, joints_at[m.log_time], meas))
    return out


def _rate_and_span(updates: list) -> tuple[float, float]:
    """Updates per second of log time over their span, and the span (s)."""
    t = np.array([u[0] for u in updates]) * 1e-9
    return (len(t) - 1) / (t[-1] - t[0]), float(t[-1] - t[0])


# -- closed loop ----------------------------------------------------------------------------------
def test_closed_loop_log_has_both_robots_at_the_rate(closed_log):
    ups = _updates(closed_log)
    closed = [u for u in ups if u[3].mode == stream_pb2.LOOP_MODE_CLOSED]
    assert len(closed) > 60, f"{len(closed)} closed-loop updates"
    for t, tf, js, _, _, _ in closed:
        assert {x.child_frame_id for x in tf.transforms} == {PLAN + n for n in LINKS} | {MEASURED + n for n in LINKS}
        assert {x.parent_frame_id for x in tf.transforms if x.parent_frame_id == "world"} == {"world"}
        assert sum(x.parent_frame_id == "world" for x in tf.transforms) == 2  # one root per robot
        assert all(x.timestamp.ToNanoseconds() == t for x in tf.transforms)
        assert [j.name for j in js.joints] == [p + n for p in (PLAN, MEASURED) for n in ROBOT.joint_names]
    rate, span = _rate_and_span(closed)
    assert rate >= 30.0, f"{rate:.1f} Hz of log time"
    assert len(closed) <= span * WALK_RATE + 2, "more updates than --log-walk-visual-rate allows"
    assert span > 2.0


def test_plan_transforms_are_forward_kinematics_of_the_setpoints(closed_log):
    offsets = []
    for _, tf, js, state, sp, _ in _updates(closed_log):
        data = _fk(state.base, sp.joint_names, sp.positions)
        for link in CHECKED:
            T = _compose(tf, link, PLAN)
            M = data.oMf[ROBOT.model.getFrameId(link)]
            assert np.allclose(T.translation, M.translation, atol=1e-9), link
            assert np.allclose(T.rotation, M.rotation, atol=1e-9), link
        assert [j.position for j in js.joints[:ROBOT.n_joints]] == list(sp.positions)
        assert [j.velocity for j in js.joints[:ROBOT.n_joints]] == list(sp.velocities)
        feet = [_compose(tf, f.frame, PLAN).translation for f in state.feet]
        stream_feet = [[f.position.x, f.position.y, f.position.z] for f in state.feet]
        offsets.append(max(np.linalg.norm(p - s) for p, s in zip(feet, stream_feet)))
    # the plan robot stands on the stream's own feet (FK of its IK step, whose base may carry the height correction)
    assert np.median(offsets) < 0.001, f"median foot offset {np.median(offsets) * 1e3:.1f} mm"


def test_measured_transforms_are_the_estimate_with_the_measured_joints(closed_log):
    drawn, kinematic = [], []
    measured = [(m.log_time, d) for m, d in _messages(closed_log) if m.topic == "/wbik/go1/measured"]
    for t, tf, js, state, _, meas in _updates(closed_log):
        if state.mode != stream_pb2.LOOP_MODE_CLOSED:
            assert not any(x.child_frame_id.startswith(MEASURED) for x in tf.transforms)
            continue
        assert meas is not None
        data = _fk(state.base_estimate, meas.joint_names, meas.joint_positions)
        for link in CHECKED:
            T = _compose(tf, link, MEASURED)
            M = data.oMf[ROBOT.model.getFrameId(link)]
            assert np.allclose(T.translation, M.translation, atol=1e-9), link
            assert np.allclose(T.rotation, M.rotation, atol=1e-9), link
        by_name = dict(zip(meas.joint_names, meas.joint_positions))
        assert [j.position for j in js.joints[ROBOT.n_joints:]] == [by_name[n] for n in ROBOT.joint_names]
        estimated = [[f.measured_position.x, f.measured_position.y, f.measured_position.z] for f in state.feet]
        feet = [_compose(tf, f.frame, MEASURED).translation for f in state.feet]
        drawn.append(max(np.linalg.norm(p - e) for p, e in zip(feet, estimated)))
        # the measurement the estimator used: one logged within 50 ms of this state (the newest logged,
        # which the visuals draw, may be a few ticks from it when the machine is busy), or, when a busy
        # machine held the log's measurements back further, the three logged nearest to it
        by_time = sorted(measured, key=lambda m: abs(m[0] - t))
        near = [d for lt, d in by_time if abs(lt - t) <= 50_000_000] or [d for _, d in by_time[:3]]
        kinematic.append(min(max(np.linalg.norm(data.oMf[ROBOT.model.getFrameId(f.frame)].translation - e)
                                 for f, e in zip(state.feet, estimated))
                             for data in (_fk(state.base_estimate, d.joint_names, d.joint_positions) for d in near)))
    # the stream's estimated feet are the estimate's pose with one measurement's kinematics, to rounding
    assert np.median(kinematic) < 1e-9, f"median foot offset {np.median(kinematic):.1e} m"
    # and the robot drawn stands on them within what the feet move between ticks
    assert np.median(drawn) < 0.01, f"median foot offset of the drawn robot {np.median(drawn) * 1e3:.1f} mm"


def test_plot_draws_velocity_and_plan_against_estimate(closed_log, tmp_path, capsys):
    w = read_walk(closed_log)
    assert w.has_closed_loop and w.closed.mean() > 0.5
    walking = np.abs(w.command[:, 0] - 0.3) < 1e-12
    assert walking.sum() > 500  # the command in force is the one the client sent
    assert np.all(w.command[~walking] == 0.0)
    assert np.isfinite(w.estimate[w.closed]).all() and np.isnan(w.estimate[~w.closed]).all()
    # the estimate in the heading frame: the robot moves forward, not sideways
    late = walking & w.closed & (w.t_state > w.t_state[walking][0] + 1.5)
    assert np.nanmean(w.estimate_velocity[late, 0]) > 0.1
    assert abs(np.nanmean(w.estimate_velocity[late, 1])) < np.nanmean(w.estimate_velocity[late, 0])
    out = tmp_path / "plots"
    assert cli.main(["plot", str(closed_log), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "no closed-loop data" not in captured.err
    names = ["base.png", "contacts.png", "feet.png", "joints.png", "velocity.png"]
    assert sorted(p.name for p in out.iterdir()) == names
    written = ("feet.png", "contacts.png", "joints.png", "velocity.png", "base.png")
    assert captured.out.split() == [str(out / n) for n in written]
    for name in ("velocity.png", "base.png"):
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.size[0] >= 1200 and img.size[1] >= 700, (name, img.size)
            assert len(img.convert("RGB").getcolors(1 << 24)) > 50  # drawn, not blank


# -- open loop ------------------------------------------------------------------------------------
def test_open_loop_log_has_the_plan_alone(open_log):
    ups = _updates(open_log)
    assert all(u[3].mode == stream_pb2.LOOP_MODE_OPEN for u in ups)
    for _, tf, js, state, sp, _ in ups:
        assert {x.child_frame_id for x in tf.transforms} == {PLAN + n for n in LINKS}
        assert [j.name for j in js.joints] == [PLAN + n for n in ROBOT.joint_names]
        data = _fk(state.base, sp.joint_names, sp.positions)
        T = _compose(tf, "FL_foot", PLAN)
        assert np.allclose(T.translation, data.oMf[ROBOT.model.getFrameId("FL_foot")].translation, atol=1e-9)
    moving = [u for u in ups if u[3].base_velocity.x > 0.05]
    rate, span = _rate_and_span(moving)
    assert rate >= 30.0 and len(moving) <= span * 50.0 + 2  # the default, 50 Hz
    assert span > 0.8


def test_plot_of_an_open_loop_log_draws_the_plan_and_says_so(open_log, tmp_path, capsys):
    out = tmp_path / "plots"
    assert cli.main(["plot", str(open_log), "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no closed-loop data" in err[0] and "open loop" in err[0], err
    for name in ("velocity.png", "base.png"):
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.size[0] >= 1200, (name, img.size)
    w = read_walk(open_log)
    assert not w.has_closed_loop and np.isnan(w.estimate_velocity).all()
    assert w.plan_velocity[:, 0].max() == pytest.approx(0.3)


# -- the parts --------------------------------------------------------------------------------------
def _walk_visuals(rate: float) -> WalkVisuals:
    tree = link_tree(ROBOT)
    return WalkVisuals(ROBOT, lambda p: TfEncoder(ROBOT, tree, p), "/wbik/go1", lambda *a: None, rate)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 40_000_000), min_size=2, max_size=400), st.sampled_from([30.0, 50.0, 100.0]))
def test_thinning_keeps_the_rate_on_a_grid(gaps, rate):
    """States at any spacing: at most span·rate + 2 updates, and an update at least every period +
    the largest gap between states (so a stream ticking faster than the rate gives the rate)."""
    w = _walk_visuals(rate)
    t = np.cumsum(gaps)
    drawn = [int(x) for x in t if w.offer("/wbik/go1/state", b"", int(x)) is not None]
    period = round(1e9 / rate)
    assert drawn[0] == t[0]
    assert len(drawn) < (t[-1] - t[0]) / period + 2
    assert np.diff(np.r_[drawn, t[-1]]).max() <= period + max(gaps[1:]) + 1
    assert w.thinned == len(t) - len(drawn)


def test_the_update_pairs_a_state_with_its_setpoints_and_the_newest_measurement_before_it():
    w = _walk_visuals(0.0)
    w.offer("/wbik/go1/measured", b"m1", 100)
    w.offer("/wbik/go1/measured", b"m3", 300)   # received later than the state below is stamped
    w.offer("/wbik/go1/measured", b"m2", 200)
    w.offer("/wbik/go1/joints", b"j", 250)
    assert w.offer("/wbik/go1/state", b"s", 250) == (b"s", b"j", b"m2")
    assert w.offer("/wbik/go2/state", b"s", 260) is None  # another namespace's channel
    w2 = _walk_visuals(0.0)
    assert w2.offer("/wbik/go1/state", b"s", 10) == (b"s", None, None)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda a: np.linalg.norm(a) > 0.1),
       st.lists(st.floats(-2, 2), min_size=6, max_size=6))
def test_heading_velocity_against_pinocchio(quat, vel):
    """(vx, vy) are the world velocity in the yaw's heading frame, wz the world z of R·ω_base."""
    qa = np.array(quat) / np.linalg.norm(quat)
    R = pin.Quaternion(qa[3], qa[0], qa[1], qa[2]).matrix()
    assume(abs(R[2, 0]) < 0.99)  # away from pitch ±90°, where the yaw is not defined
    yaw = pin.rpy.matrixToRpy(R)[2]
    v, w_base = np.array(vel[:3]), np.array(vel[3:])
    got = heading_velocity(qa[None, :], v[None, :], w_base[None, :])[0]
    c, s = np.cos(yaw), np.sin(yaw)
    assert np.allclose(got[:2], [c * v[0] + s * v[1], -s * v[0] + c * v[1]], atol=1e-9)
    assert got[2] == pytest.approx((R @ w_base)[2], abs=1e-9)
    assert yaw_of(qa[None, :])[0] == pytest.approx(yaw, abs=1e-9)


def test_running_mean_ignores_gaps():
    t = np.arange(100) * 0.01
    v = np.ones((100, 1))
    v[40:60] = np.nan
    v[80:] = 3.0
    m = running_mean(t, v, 0.1)
    assert np.isnan(m[40:60]).all() and np.allclose(m[:30], 1.0) and np.allclose(m[90:], 3.0)
    assert 1.0 < m[78, 0] < 3.0


def test_the_foxglove_layout_opens_a_walk_log_with_both_robots_targets_and_plots(closed_log):
    """docs/foxglove-layout.json refers only to what a walk's log holds: two URDF layers whose topic
    source is a channel of a type Foxglove's URDF layer lists (std_msgs/msg/String), with the frame
    prefixes the log's /tf has; the targets and the scene; plot paths that are fields of the
    logged messages."""
    import json

    from helpers import ROOT
    from wbik.server.mcaplog.reading import decoder_for
    from wbik.server.mcaplog.ros2 import URDF_TOPIC_SCHEMAS

    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    contents = read_log(closed_log)
    (three_d,) = [v for k, v in panels.items() if k.startswith("3D!")]
    urdfs = [v for v in three_d["layers"].values() if v["layerId"] == "foxglove.Urdf"]
    assert sorted(u["framePrefix"] for u in urdfs) == ["measured/", "plan/"]
    frames = {t.child_frame_id for m, d in decode_all(contents) if m.topic == "/tf" for t in d.transforms}
    for u in urdfs:
        assert u["sourceType"] == "topic" and contents.channels[u["topic"]] in URDF_TOPIC_SCHEMAS
        assert any(f.startswith(u["framePrefix"]) for f in frames), u["framePrefix"]
    assert three_d["followTf"] == "world"
    for topic in three_d["topics"]:
        assert topic in contents.channels, topic
    # the walk's foot targets: one sphere per foot at the target of the state it was drawn from
    decoded = list(decode_all(contents))
    targets = [d for m, d in decoded if m.topic == "/wbik/go1/walk/targets"]
    states = {m.log_time: d for m, d in decoded if m.topic == "/wbik/go1/state"}
    drawn = [(m.log_time, d) for m, d in decoded if m.topic == "/wbik/go1/walk/targets"]
    assert len(targets) > 50
    for t, update in drawn[::25]:
        (entity,) = update.entities
        assert entity.frame_id == "world"
        st = states[t]
        assert [(s.pose.position.x, s.pose.position.z) for s in entity.spheres] == [
            (f.target.x, f.target.z) for f in st.feet]
    paths = [p["value"] for v in panels.values() for p in v.get("paths", [])]
    assert len(paths) >= 5
    for path in paths:
        topic, _, fields = path.partition(".")
        cls = decoder_for(contents.channels[topic], contents.schemas[contents.channels[topic]])
        descriptor = cls.DESCRIPTOR
        for name in fields.split("."):
            field = descriptor.fields_by_name[name]  # KeyError: no such field
            descriptor = field.message_type
        assert descriptor is None, path  # a number, not a message
    (log_panel,) = [v for k, v in panels.items() if k.startswith("Log!")]
    assert log_panel["topicToRender"] in contents.channels
