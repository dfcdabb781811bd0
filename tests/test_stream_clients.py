"""The streaming clients: `wbik walk` (scripted, over a real router), direct foot commands,
`wbik plot` on the resulting MCAP log, and the offline parts of `wbik teleop` and `wbik view`."""

from __future__ import annotations

import json
import time

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from wbik.core import load_robot
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.cli.plot import contact_intervals, read_walk
from wbik.server.cli.teleop import TeleopState, _robot_keys, apply_key
from wbik.server.cli.view import configuration, stick_segments, terrain_mesh
from wbik.server.cli.walk import CommandPublisher, load_script
from wbik.server.stream import StreamOptions
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client import cli


@pytest.fixture
def stream_app(router, tmp_path):
    opts = AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                      log_path=str(tmp_path / "walk.mcap"),
                      stream=StreamOptions(terrain="slope:0.05"))
    app = ServiceApp(opts)
    yield app
    app.close()


def test_walk_cli_feet_command_and_plot(router, stream_app, tmp_path, capsys):
    script = tmp_path / "walk.json"
    script.write_text(json.dumps({"gait": "trot", "segments": [{"duration": 1.2, "vx": 0.4},
                                                               {"duration": 0.6, "wz": 0.5, "gait": "walk"}]}))
    code = cli.main(["walk", str(script), "--connect", router, "--progress", "--rate", "40"])
    assert code == 0
    err = capsys.readouterr().err
    assert "100.0%" in err and "seg 2/2" in err

    with CommandPublisher("go1", connect=[router]) as pub:
        assert pub.wait_for_state(5.0)
        # wait until standing after the stop the script sent
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (
            pub.latest().gait == "stand" and all(f.contact for f in pub.latest().feet)
        ):
            time.sleep(0.02)
        s = pub.latest()
        assert s.gait == "stand", s
        fl = s.feet[0].target
        goal = (fl.x + 0.03, fl.y, fl.z + 0.06)
        feet_pub = pub.session.declare_publisher("wbik/go1/cmd/feet")

        def lifted_to_goal(m) -> bool:
            p = m.feet[0].position
            return not m.feet[0].contact and np.linalg.norm(np.array([p.x, p.y, p.z]) - goal) < 2e-3

        seq, deadline = 0, time.monotonic() + 10.0  # ~0.2 s are needed at the 0.4 m/s foot speed
        while not lifted_to_goal(pub.latest()) and time.monotonic() < deadline:
            seq += 1
            fc = stream_pb2.FeetCommand(sequence=seq)
            t = fc.feet.add(frame="FL_foot")
            t.position.x, t.position.y, t.position.z = goal
            feet_pub.put(fc.SerializeToString())
            time.sleep(0.02)
        s = pub.latest()
        assert not s.feet[0].contact and all(f.contact for f in s.feet[1:])
        p = s.feet[0].position
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - goal) < 2e-3
        feet_pub.undeclare()
    stream_app.close()

    w = read_walk(tmp_path / "walk.mcap")
    assert w.feet == ["FL_foot", "FR_foot", "RL_foot", "RR_foot"] and len(w.joint_names) == 12
    assert len(w.t_state) == len(w.t_joints) > 500
    assert w.base[-1, 0] - w.base[0, 0] > 0.2                      # it walked forward
    assert len(contact_intervals(w.t_state, w.contacts[:, 1])) >= 3  # FR stepped
    out = tmp_path / "plots"
    assert cli.main(["plot", str(tmp_path / "walk.mcap"), "-o", str(out)]) == 0
    for name in ("feet.png", "contacts.png", "joints.png"):
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.size[0] > 500


def test_plot_rejects_a_log_without_walking(tmp_path, capsys):
    from wbik.server.mcaplog import McapLog

    path = tmp_path / "empty.mcap"
    McapLog(path).close()
    assert cli.main(["plot", str(path)]) == 3
    assert "no wbik.v1.RobotState" in capsys.readouterr().err


def test_walk_script_errors(tmp_path):
    bad = tmp_path / "bad.json"
    for doc, match in (([], "non-empty"), ([{"vx": 1}], "duration"), ([{"duration": 1, "speed": 2}], "unknown fields"),
                       ([{"duration": 1, "gait": "gallop"}], "gait")):
        bad.write_text(json.dumps(doc))
        with pytest.raises(ValueError, match=match):
            load_script(bad)
    assert cli.main(["walk", str(bad), "--connect", "tcp/127.0.0.1:9"]) == 2


def test_teleop_keys():
    s = TeleopState()
    for k in ("KEY_UP", "KEY_UP", "KEY_LEFT", "a"):
        s = apply_key(s, k)
    assert (s.vx, s.vy, s.wz) == (0.2, 0.1, 0.2)
    assert apply_key(s, " ").command().is_zero
    st = apply_key(s, "s")
    assert st.command().gait == "stand" and st.command().is_zero
    assert apply_key(st, "KEY_UP").command().gait is None   # the service's own gait until one is picked
    assert apply_key(s, "g").gait == "trot" and apply_key(apply_key(s, "g"), "g").gait == "walk"
    assert apply_key(s, "4").gait == "bound"
    assert apply_key(s, "+").height == pytest.approx(0.275)
    # a biped (its state reports a support phase): walk is its only gait, +/- start from its own height
    state = stream_pb2.RobotState(support="stand")
    state.base.position.z = 0.79
    height, gaits = _robot_keys(state)
    assert gaits == ("walk",) and apply_key(s, "g", height, gaits).gait == "walk"
    assert apply_key(s, "2", height, gaits) == s and apply_key(s, "1", height, gaits).gait == "walk"
    assert apply_key(s, "-", height, gaits).height == pytest.approx(0.78)
    walking = apply_key(apply_key(s, "g", height, gaits), "KEY_UP", height, gaits)
    assert apply_key(walking, " ", height, gaits).gait is None   # stopping: no stepping in place
    assert apply_key(apply_key(s, "g"), " ").gait == "trot"      # a quadruped keeps its pick (it stands by itself)
    assert _robot_keys(stream_pb2.RobotState())[1] == ("trot", "walk", "pace", "bound")
    for _ in range(30):
        s = apply_key(s, "KEY_UP")
    assert s.vx == 1.0
    assert apply_key(s, "q").quit and apply_key(s, "x") == s


def test_view_reconstructs_the_configuration():
    robot = load_robot("go1")
    rng = np.random.default_rng(0)
    q = robot.random_q(rng, margin=0.1)
    q[:3] = (0.3, -0.2, 0.28)
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.05, -0.1, 0.7)).coeffs()
    st = stream_pb2.RobotState()
    st.base.position.x, st.base.position.y, st.base.position.z = q[:3]
    o = st.base.orientation
    o.x, o.y, o.z, o.w = q[3:7]
    js = stream_pb2.JointSetpoints(joint_names=list(reversed(robot.joint_names)),
                                   positions=list(reversed(q[robot.idx_q].tolist())))
    np.testing.assert_allclose(configuration(robot, st, js), q, atol=1e-15)
    seg = stick_segments(robot, q)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    np.testing.assert_allclose(seg[-1], data.oMf[robot.frame_id(robot.feet[-1])].translation)
    verts, tris = terrain_mesh("slope:0.1", n=11, size=2.0)
    np.testing.assert_allclose(verts[:, 2], 0.1 * verts[:, 0])
    assert tris.max() == len(verts) - 1
