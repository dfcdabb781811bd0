"""The Foxglove channels in a real service log: URDF, /tf from FK, joint states, targets, scene."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from wbik.core import Configuration, load_robot
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.mcaplog.ros2 import URDF_TOPIC_SCHEMAS, RosStringDecoderFactory
from wbik.server.mcaplog.visuals import TfEncoder, link_tree
from wbik.server.zenoh_config import ZenohOptions

from wbik_client import WbikClient
from wbik_client.client import make_request

ROBOT = load_robot("go1")
STAND = Configuration(ROBOT, ROBOT.q_stand)
FEET = {f: STAND.position(f) for f in ROBOT.feet}


@pytest.fixture
def logged(router, tmp_path):
    """Run 6 requests (one foot lifted step by step, one unreachable) through a service with every visual kept."""
    path = tmp_path / "vis.mcap"
    opts = AppOptions(zenoh=ZenohOptions(mode="peer", connect=[router]), log_path=str(path), log_visual_rate=0)
    app = ServiceApp(opts)
    sent = []
    try:
        with WbikClient("go1", connect=[router], timeout=10) as c:
            assert c.wait_for_service(10)
            for k in range(6):
                feet = {f: p.copy() for f, p in FEET.items()}
                feet["FL_foot"] = feet["FL_foot"] + [0.0, 0.0, 0.02 * k if k < 5 else 2.0]  # the last is out of reach
                base = (ROBOT.q_stand[:3].tolist(), [0, 0, 0, 1])
                req = make_request({f: p.tolist() for f, p in feet.items()}, base, request_id=f"v{k}")
                sent.append((req, c.call(req)))
    finally:
        app.close()
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory(), RosStringDecoderFactory()])
        by_topic: dict[str, list] = {}
        schemas = {}
        for schema, channel, message, decoded in r.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message, decoded))
            schemas[channel.topic] = schema.name
    return sent, by_topic, schemas


def compose(tfs, frame: str) -> pin.SE3:
    """world → frame by walking the parent links of one FrameTransforms message."""
    by_child = {t.child_frame_id: t for t in tfs.transforms}
    T = pin.SE3.Identity()
    while frame != "world":
        t = by_child[frame]
        q = t.rotation
        p = t.translation
        T = pin.SE3(pin.Quaternion(q.w, q.x, q.y, q.z).matrix(), np.array([p.x, p.y, p.z])) * T
        frame = t.parent_frame_id
    return T


def test_channels_use_foxglove_schemas(logged):
    _, by_topic, schemas = logged
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/joint_states"] == "foxglove.JointStates"
    assert schemas["/wbik/go1/targets/feet"] == "foxglove.PosesInFrame"
    assert schemas["/wbik/go1/scene"] == "foxglove.SceneUpdate"
    assert schemas["/robot_description"] in URDF_TOPIC_SCHEMAS  # what a URDF layer's topic source lists
    for topic in ("/tf", "/joint_states", "/wbik/go1/targets/feet", "/wbik/go1/scene"):
        assert len(by_topic[topic]) == 6, topic


def test_robot_description_is_the_urdf(logged):
    _, by_topic, _ = logged
    [(msg, desc)] = by_topic["/robot_description"]
    assert desc.data == ROBOT.urdf_path.read_text()
    assert msg.log_time <= by_topic["/wbik/go1/solve/request"][0][0].log_time  # there before the first request


def test_tf_is_forward_kinematics_of_each_reply(logged):
    sent, by_topic, _ = logged
    links = {f.name for f in ROBOT.model.frames if f.type == pin.FrameType.BODY}
    for (_, reply), (msg, tfs), (rmsg, _) in zip(sent, by_topic["/tf"], by_topic["/wbik/go1/solve/reply"]):
        assert msg.log_time == rmsg.log_time  # stamped like the reply it shows
        assert {t.child_frame_id for t in tfs.transforms} == links
        b = reply.base
        o = b.orientation
        joints = np.array(reply.joint_positions)
        q = ROBOT.make_q([b.position.x, b.position.y, b.position.z], [o.x, o.y, o.z, o.w], joints)
        conf = Configuration(ROBOT, q)
        for link in ("trunk", "FL_foot", "RR_calf", "FR_thigh_rotor"):
            T = compose(tfs, link)
            assert np.allclose(T.translation, conf.position(link), atol=1e-12), link
            assert np.allclose(T.rotation, conf.placement(link).rotation, atol=1e-12), link


def test_joint_states_targets_and_markers(logged):
    sent, by_topic, _ = logged
    channels = (by_topic["/joint_states"], by_topic["/wbik/go1/targets/feet"], by_topic["/wbik/go1/scene"])
    for (req, reply), (_, js), (_, poses), (_, scene) in zip(sent, *channels):
        assert [j.name for j in js.joints] == list(reply.joint_names)
        assert [j.position for j in js.joints] == list(reply.joint_positions)
        assert poses.frame_id == "world"
        targets = [(t.position.x, t.position.y, t.position.z) for t in req.feet]
        assert [(p.position.x, p.position.y, p.position.z) for p in poses.poses] == targets
        [entity] = scene.entities
        assert len(entity.spheres) == 4 and len(entity.cubes) == 1
        [skeleton] = entity.lines
        assert len(skeleton.indices) == 2 * (len(skeleton.points) - 1)
        b, o = reply.base.position, reply.base.orientation
        at = Configuration(ROBOT, ROBOT.make_q([b.x, b.y, b.z], [o.x, o.y, o.z, o.w], np.array(reply.joint_positions)))
        # the points of this reply (the line list is kept and refilled), one per link at its origin
        origins = [at.data.oMf[fid].translation for fid, _ in link_tree(ROBOT)]
        assert np.allclose([(p.x, p.y, p.z) for p in skeleton.points], origins, rtol=0, atol=1e-14)
        links = [ROBOT.model.frames[fid].name for fid, _ in link_tree(ROBOT)]
        assert {(links[i], links[j]) for i, j in zip(skeleton.indices[::2], skeleton.indices[1::2])} == {
            (ROBOT.model.frames[parent].name, ROBOT.model.frames[fid].name)
            for fid, parent in link_tree(ROBOT) if parent is not None}
        residual = {r.name: r.residual for r in reply.residuals}
        for t, s in zip(req.feet, entity.spheres):
            reached = residual[t.frame] <= 1e-6
            assert (s.color.g > s.color.r) == reached
    unreachable = by_topic["/wbik/go1/scene"][-1][1].entities[0].spheres[0]
    assert unreachable.color.r > unreachable.color.g  # the out-of-reach foot is shown red


def plain_transforms(robot, oMf, stamp, prefix: str = "") -> bytes:
    """``/tf``'s transforms built as the schema reads, one message per link (what TfEncoder assembles):
    a link fixed to its parent (the same joint) at its transform in the standing configuration."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    frames = robot.model.frames
    stand = Configuration(robot, robot.q_stand).data.oMf
    out = FrameTransforms()
    for fid, parent in link_tree(robot):
        fixed = parent is not None and frames[fid].parentJoint == frames[parent].parentJoint
        T = oMf[fid] if parent is None else (stand if fixed else oMf)[parent].actInv((stand if fixed else oMf)[fid])
        x, y, z, w = pin.Quaternion(T.rotation).coeffs()
        t = out.transforms.add(parent_frame_id="world" if parent is None else prefix + robot.model.frames[parent].name,
                               child_frame_id=prefix + robot.model.frames[fid].name, timestamp=stamp)
        t.translation.x, t.translation.y, t.translation.z = T.translation
        t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = x, y, z, w
    return out.SerializeToString()


@pytest.mark.parametrize("name", ["go1", "solo12", "talos"])
def test_tf_encoder_gives_the_bytes_of_the_plain_message(name):
    """Byte for byte, at random configurations and at timestamps of every encoded length (0, seconds
    only, nanoseconds only, both), the kept tags and lengths of one length reused for another."""
    from google.protobuf.timestamp_pb2 import Timestamp

    robot = load_robot(name)
    tree = link_tree(robot)
    encoders = {prefix: TfEncoder(robot, tree, prefix) for prefix in ("", "plan/")}
    rng = np.random.default_rng(7)
    lo = np.maximum(robot.model.lowerPositionLimit, -2.0)
    hi = np.minimum(robot.model.upperPositionLimit, 2.0)
    for ns in (0, 3, 5 * 10**9, 1_766_500_000_123_456_789, 1_766_500_000 * 10**9, 17, 1_766_500_000_000_000_001):
        q = pin.randomConfiguration(robot.model, lo, hi)
        q[7:] = rng.uniform(lo[7:], hi[7:])
        at = Configuration(robot, q)
        stamp = Timestamp()
        stamp.FromNanoseconds(ns)
        for prefix, enc in encoders.items():
            assert enc.encode(at.data.oMf, stamp) == plain_transforms(robot, at.data.oMf, stamp, prefix), (ns, prefix)

