"""The robot's MJCF, built in memory from its URDF and pinocchio model (meshes ignored).

:func:`robot_model` writes one MuJoCo body per pinocchio joint (the free-flyer root is the base
link, each actuated joint's body is its child link), so the links a URDF hangs on fixed joints
(rotors, the IMU board, the feet) are merged into their moving parent exactly as pinocchio merges
their inertia:

* ``<inertial>``: pinocchio's body inertia (mass, centre of mass, full 3×3 inertia at the centre
  of mass), i.e. the URDF inertials of the link and of everything fixed to it;
* ``<joint>``: hinge (revolute) or slide (prismatic) about the axis of the URDF joint, ``range``
  its URDF limits, ``damping``/``frictionloss`` from the URDF ``<dynamics>`` and ``armature``
  (see :mod:`wbik.sim.params`);
* collision geoms: the URDF's own primitive ``<collision>`` geometry (box, cylinder, sphere) of
  the links merged into the body, at their URDF origins; mesh collisions are skipped (the Go1's
  and A1's URDFs have primitives only; the Go2's are meshes, so its model collides with its feet
  only);
* per foot frame, a sphere centred on the frame (in these URDFs the foot frame is the centre of
  the foot's collision sphere, radius 0.02 m: a foot standing on the ground has its frame one
  radius above it) with the foot contact parameters, and a site of the same name;
* for a biped with flat soles (:func:`wbik.core.walking.soles.robot_soles`: the G1's four corner
  spheres, Talos' 0.2 × 0.13 m sole), instead of the sphere a box per foot: the sole's bounding
  rectangle, ``SOLE_THICKNESS`` thick, its bottom face the sole's plane (``depth`` below the foot
  frame), with the foot contact parameters; MuJoCo's box–plane contact puts up to four points on
  its corners, so a standing sole holds moments (a centre of pressure anywhere in it). The foot
  link's own primitive collisions (the G1's 5 mm corner spheres) are left out;
* per foot a ``touch`` sensor on a site ``<foot>_touch`` (the foot's sphere or box, 5 mm larger):
  the normal force of the foot's contacts, computed by MuJoCo at each step;
* a site ``imu`` at the base frame (the IMU reads in base axes at the base origin), a gyro and an
  accelerometer on it;
* one ``general`` actuator per actuated joint (the PD + feedforward motor of
  :mod:`wbik.sim.params`), ``forcerange`` the URDF effort limit;
* the ground of the terrain (:mod:`wbik.sim.terrain_geoms`) and a keyframe ``stand``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from wbik.core.robot import Robot
from wbik.core.walking.soles import Sole, robot_soles
from wbik.core.walking.terrain import FlatTerrain, Terrain

from .model import IMU_SITE, TOUCH_MARGIN, SimModel, add_world, to_string, touch_site
from .params import DEFAULT_FOOT_RADIUS, PhysicsParams

MIN_GEOM_SIZE = 0.005  # m: smaller URDF collision primitives (the IMU board's 1 mm box) are left out
SOLE_THICKNESS = 0.01  # m, the box of a flat sole (its bottom face is the sole)


def _fmt(*v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _wxyz(R: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(R)
    return np.array([q.w, q.x, q.y, q.z])


def urdf_collisions(urdf_xml: str) -> dict[str, list[tuple[str, tuple[float, ...], pin.SE3]]]:
    """Per URDF link, its primitive collision geometry: (MuJoCo type, MuJoCo size, pose in the link)."""
    out: dict[str, list] = {}
    root = ET.fromstring(urdf_xml)
    for link in root.findall("link"):
        items = []
        for col in link.findall("collision"):
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            g = geom[0]
            origin = col.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
            pose = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
            if g.tag == "box":
                size = tuple(float(v) / 2 for v in g.get("size").split())
                items.append(("box", size, pose))
            elif g.tag == "cylinder":
                items.append(("cylinder", (float(g.get("radius")), float(g.get("length")) / 2), pose))
            elif g.tag == "capsule":
                items.append(("capsule", (float(g.get("radius")), float(g.get("length")) / 2), pose))
            elif g.tag == "sphere":
                items.append(("sphere", (float(g.get("radius")),), pose))
            # meshes: skipped (no mesh files at run time)
        out[link.get("name")] = items
    return out


def _child_link(model: pin.Model, jid: int) -> str:
    """The URDF link a joint moves: the first body frame attached to it."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == jid:
            return f.name
    return model.names[jid]


def standing_configuration(robot: Robot, terrain: Terrain, foot_radius: float,
                           x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """``robot.q_stand`` moved to (x, y) and lifted so the lowest foot sphere touches the terrain."""
    q = robot.q_stand.copy()
    q[0], q[1] = x, y
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    gaps = []
    for foot in robot.feet:
        p = data.oMf[robot.frame_id(foot)].translation
        gaps.append(p[2] - foot_radius - terrain.height(p[0], p[1]))
    q[2] -= min(gaps)
    return q


def robot_model(robot: Robot, terrain: Terrain | None = None, params: PhysicsParams | None = None) -> SimModel:
    """The MJCF of ``robot`` (a floating robot with a URDF) on ``terrain`` (default flat)."""
    terrain = terrain if terrain is not None else FlatTerrain()
    params = params or PhysicsParams()
    if not robot.floating:
        raise ValueError(f"robot {robot.name!r} has a fixed base: the simulator runs legged robots")
    urdf_xml = robot.urdf_xml if robot.urdf_xml is not None else robot.urdf_path.read_text()
    collisions = urdf_collisions(urdf_xml)
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    jp = params.joints
    cp = params.contact

    # Which URDF links (frames) ride on which pinocchio joint, and where.
    links_of: dict[int, list[tuple[str, pin.SE3]]] = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            links_of.setdefault(f.parentJoint, []).append((f.name, f.placement))
    foot_frames = {foot: model.frames[robot.frame_id(foot)] for foot in robot.feet}

    # Foot radius: the URDF's sphere centred on the foot frame, where there is one.
    radius = cp.foot_radius
    if radius is None:
        found = [
            s[0]
            for foot in robot.feet
            for (t, s, pose) in collisions.get(foot, [])
            if t == "sphere" and np.linalg.norm(pose.translation) < 1e-3
        ]
        radius = max(found) if found else DEFAULT_FOOT_RADIUS
    found_soles = robot_soles(robot) if len(robot.feet) == 2 else None
    soles: dict[str, Sole] = {s.frame: s for s in found_soles} if found_soles else {}
    if soles:
        radius = float(np.mean([s.depth for s in soles.values()]))  # how far below its frame a sole touches

    root = ET.Element("mujoco", {"model": robot.name})
    ET.SubElement(root, "compiler", {"angle": "radian", "autolimits": "true", "balanceinertia": "true"})
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom",
                  {"contype": "1", "conaffinity": "0", "condim": "3", "friction": f"{cp.body_friction!r} 0.005 0.0001",
                                    "rgba": "0.7 0.72 0.78 1", "group": "1"})
    ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    actuator = ET.SubElement(root, "actuator")
    sensor = ET.SubElement(root, "sensor")
    foot_geoms = []

    def body_of(jid: int, parent_el: ET.Element) -> None:
        name = _child_link(model, jid)
        placement = model.jointPlacements[jid]
        attrs = {"name": name}
        if jid > 1:
            attrs.update(pos=_fmt(*placement.translation), quat=_fmt(*_wxyz(placement.rotation)))
        body = ET.SubElement(parent_el, "body", attrs)
        inertia = model.inertias[jid]
        tensor = inertia.inertia
        ET.SubElement(body, "inertial", {
            "pos": _fmt(*inertia.lever), "mass": repr(max(float(inertia.mass), 1e-6)),
            "fullinertia": _fmt(tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1], tensor[0, 2], tensor[1, 2])})
        if jid == 1:
            ET.SubElement(body, "freejoint", {"name": model.names[jid]})
            ET.SubElement(body, "site",
                          {"name": IMU_SITE, "pos": "0 0 0", "size": "0.01", "rgba": "1 0 0 1", "group": "4"})
        else:
            jname = model.names[jid]
            S = np.array(data.joints[jid].S).reshape(6)
            kind = "hinge" if np.linalg.norm(S[3:]) > 0.5 else "slide"
            axis = S[3:] if kind == "hinge" else S[:3]
            iq, iv = model.joints[jid].idx_q, model.joints[jid].idx_v
            ET.SubElement(body, "joint", {
                "name": jname, "type": kind, "axis": _fmt(*axis),
                "range": _fmt(model.lowerPositionLimit[iq], model.upperPositionLimit[iq]),
                "damping": repr(float(jp.damping if jp.damping is not None else model.damping[iv])),
                "frictionloss": repr(float(jp.frictionloss if jp.frictionloss is not None else model.friction[iv])),
                "armature": repr(float(jp.armature)),
            })
            effort = float(model.effortLimit[iv])
            ET.SubElement(actuator, "general", {
                "name": jname, "joint": jname, "gaintype": "fixed",
                "gainprm": "1", "biastype": "affine", "biasprm": "0 0 0",
                "ctrllimited": "false", "forcelimited": "true", "forcerange": _fmt(-effort, effort),
            })
        for link, frame_pose in links_of.get(jid, []):
            for k, (gtype, size, pose) in enumerate(collisions.get(link, [])):
                if link in foot_frames and gtype == "sphere" and np.linalg.norm(pose.translation) < 1e-3:
                    continue  # the foot sphere, added below with the contact parameters
                if link in soles:
                    continue  # the sole's box, added below, stands for the foot's own primitives
                if max(size) < MIN_GEOM_SIZE:
                    continue
                p = frame_pose * pose
                attrs = {"name": f"{link}_collision{k}", "type": gtype, "size": _fmt(*size),
                         "pos": _fmt(*p.translation), "quat": _fmt(*_wxyz(p.rotation))}
                if params.collision == "feet":
                    attrs["contype"] = "0"
                ET.SubElement(body, "geom", attrs)
        for foot, frame in foot_frames.items():
            if frame.parentJoint == jid and foot in soles:
                _sole_geoms(body, foot, frame.placement, soles[foot], cp)
                foot_geoms.append(foot)
            elif frame.parentJoint == jid:
                pos = _fmt(*frame.placement.translation)
                ET.SubElement(body, "geom", {
                    "name": foot, "type": "sphere", "size": repr(float(radius)), "pos": pos, "priority": "1",
                    "condim": str(cp.condim), "friction": f"{cp.foot_friction!r} 0.005 0.0001",
                    "solref": _fmt(*cp.solref), "solimp": _fmt(*cp.solimp), "rgba": "0.15 0.15 0.15 1",
                })
                ET.SubElement(body, "site", {"name": foot, "pos": pos, "size": repr(float(radius) * 0.5), "group": "4"})
                ET.SubElement(body, "site", {"name": touch_site(foot), "pos": pos,
                                             "size": repr(float(radius) + TOUCH_MARGIN),
                                             "group": "5", "rgba": "0 0 0 0"})
                foot_geoms.append(foot)
        for child in range(jid + 1, model.njoints):
            if model.parents[child] == jid:
                body_of(child, body)

    body_of(1, world)
    ET.SubElement(sensor, "gyro", {"name": "imu_gyro", "site": IMU_SITE})
    ET.SubElement(sensor, "accelerometer", {"name": "imu_accel", "site": IMU_SITE})
    for foot in robot.feet:
        ET.SubElement(sensor, "touch", {"name": touch_site(foot), "site": touch_site(foot)})

    error = add_world(root, terrain, params)
    q_stand = standing_configuration(robot, terrain, radius)
    key = ET.SubElement(root, "keyframe")
    ET.SubElement(key, "key", {"name": "stand", "qpos": _fmt(*_mujoco_qpos(robot, q_stand))})
    return SimModel(
        name=robot.name, xml=to_string(root), joint_names=tuple(robot.joint_names), feet=tuple(robot.feet),
        foot_geoms=tuple(robot.feet), foot_sites=tuple(robot.feet), base_body=_child_link(model, 1), motors="pd",
        foot_radius=float(radius), terrain=terrain, params=params, q_stand=q_stand, terrain_max_error=error,
    )


def _sole_geoms(body: ET.Element, foot: str, placement: pin.SE3, sole: Sole, cp) -> None:
    """A flat sole's box (the foot contact parameters), the foot frame's site and the touch site."""
    x0, x1, y0, y1 = sole.box
    hz = SOLE_THICKNESS / 2
    centre = placement * pin.SE3(np.eye(3), np.array([(x0 + x1) / 2, (y0 + y1) / 2, -sole.depth + hz]))
    pos, quat = _fmt(*centre.translation), _fmt(*_wxyz(centre.rotation))
    half = ((x1 - x0) / 2, (y1 - y0) / 2, hz)
    ET.SubElement(body, "geom", {
        "name": foot, "type": "box", "size": _fmt(*half), "pos": pos, "quat": quat, "priority": "1",
        "condim": str(cp.condim), "friction": f"{cp.foot_friction!r} 0.005 0.0001",
        "solref": _fmt(*cp.solref), "solimp": _fmt(*cp.solimp), "rgba": "0.15 0.15 0.15 1",
    })
    ET.SubElement(body, "site", {"name": foot, "pos": _fmt(*placement.translation), "size": "0.01", "group": "4"})
    ET.SubElement(body, "site", {"name": touch_site(foot), "type": "box", "pos": pos, "quat": quat,
                                 "size": _fmt(*(h + TOUCH_MARGIN for h in half)), "group": "5", "rgba": "0 0 0 0"})


def _mujoco_qpos(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration in MuJoCo's qpos order for :func:`robot_model`'s tree (joints in model order)."""
    x, y, z, w = q[3:7]
    return np.concatenate([q[0:3], [w, x, y, z], q[robot.idx_q]])
