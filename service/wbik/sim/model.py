"""A simulation model: the MJCF document and how its names map onto the robot's.

Both model sources produce one: :func:`wbik.sim.mjcf.robot_model` (built from the robot's URDF,
the product's own) and :func:`wbik.sim.menagerie.menagerie_model` (an MJCF file written by
others, for cross-checks). :class:`wbik.sim.simulation.Simulation` needs nothing else.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from wbik.core.walking.terrain import Terrain

from .params import PhysicsParams
from .terrain_geoms import terrain_geoms

IMU_SITE = "imu"
TOUCH_MARGIN = 0.005  # m: a foot's touch-sensor site is its sphere grown by this (contact points lie inside)


def touch_site(foot_site: str) -> str:
    """The name of the touch-sensor site (and sensor) of a foot."""
    return f"{foot_site}_touch"


@dataclass
class SimModel:
    """What a :class:`Simulation` runs.

    ``joint_names`` are the controller's joints in its order (``robot.joint_names``), which are
    also the MuJoCo joint names; ``feet`` the controller's foot frames (``robot.feet``) with, per
    foot, the MuJoCo geom that touches the ground (``foot_geoms``; a tuple of names where several
    do, as a model's foot capsules) and a site at the foot frame (``foot_sites``, the centre of
    the foot sphere, or the sole's frame). ``motors`` is ``"pd"`` (one ``general``
    actuator per joint taking (q, q̇, kp, kd, τ)) or ``"servo"`` (the file's own position servos:
    a command's q only). ``q_stand`` is a standing configuration on the terrain, in pinocchio's
    order (base xyz, quaternion xyzw, joints).
    """

    name: str
    xml: str
    joint_names: tuple[str, ...]
    feet: tuple[str, ...]
    foot_geoms: tuple[str | tuple[str, ...], ...]   # per foot, its ground-touching geom (or geoms)
    foot_sites: tuple[str, ...]
    base_body: str
    motors: str
    foot_radius: float               # how far below its frame a foot touches: a sphere's radius, a sole's depth
    terrain: Terrain
    params: PhysicsParams
    q_stand: np.ndarray
    terrain_max_error: float = 0.0  # m, how far the MuJoCo ground may be from terrain.height
    imu_site: str = IMU_SITE

    def compile(self) -> mujoco.MjModel:
        """A fresh MjModel (each Simulation owns one: commands write the motors' gains into it)."""
        return mujoco.MjModel.from_xml_string(self.xml)


def add_world(root: ET.Element, terrain: Terrain, params: PhysicsParams) -> float:
    """Add options, visuals, the ground of ``terrain`` and light to an MJCF tree; returns the terrain's error bound.

    An existing ``<option>`` keeps its other settings (a model's own friction cone and impratio
    belong to its contact model); the timestep, integrator and gravity are set from ``params``.
    """
    for el in root.findall("visual"):
        root.remove(el)
    opt = root.find("option")
    if opt is None:
        opt = ET.Element("option", {"cone": params.cone})
    else:
        root.remove(opt)
    opt.attrib.update(timestep=repr(params.timestep), integrator=params.integrator, gravity="0 0 -9.81")
    vis = ET.Element("visual")
    ET.SubElement(vis, "headlight", {"diffuse": "0.6 0.6 0.6", "ambient": "0.3 0.3 0.3", "specular": "0 0 0"})
    ET.SubElement(vis, "global", {"azimuth": "120", "elevation": "-20", "offwidth": "1280", "offheight": "720"})
    root.insert(0, vis)
    root.insert(0, opt)
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture",
                  {"name": "ground", "type": "2d", "builtin": "checker", "mark": "edge", "rgb1": "0.2 0.3 0.4",
                                     "rgb2": "0.1 0.2 0.3", "markrgb": "0.8 0.8 0.8", "width": "300", "height": "300"})
    ET.SubElement(asset, "material", {"name": "ground", "texture": "ground", "texuniform": "true",
                                      "texrepeat": "5 5", "reflectance": "0.1"})
    ET.SubElement(asset, "material", {"name": "step", "rgba": "0.45 0.55 0.65 1"})
    ET.SubElement(asset, "texture", {"type": "skybox", "builtin": "gradient", "rgb1": "0.3 0.5 0.7",
                                     "rgb2": "0 0 0", "width": "512", "height": "3072"})
    geoms = terrain_geoms(terrain)
    asset.extend(geoms.assets)
    world = root.find("worldbody")
    for i, g in enumerate(geoms.geoms):
        g.set("friction", f"{params.contact.foot_friction!r} 0.005 0.0001")
        g.set("group", "0")
        world.insert(i, g)
    world.insert(0, ET.Element("light", {"pos": "0 0 5", "dir": "0 0 -1", "directional": "true"}))
    return geoms.max_error


def to_string(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def imu_sensors(root: ET.Element) -> ET.Element:
    """The model's ``<sensor>`` section (made if missing) with the IMU's gyro and accelerometer at ``IMU_SITE``."""
    sensor = root.find("sensor")
    if sensor is None:
        sensor = ET.SubElement(root, "sensor")
    ET.SubElement(sensor, "gyro", {"name": "imu_gyro", "site": IMU_SITE})
    ET.SubElement(sensor, "accelerometer", {"name": "imu_accel", "site": IMU_SITE})
    return sensor


def pd_actuators(root: ET.Element, joint_names) -> None:
    """Replace the model's actuators by one torque motor per joint (the PD runs outside MuJoCo), each limited to
    the joint's force range as MuJoCo compiles the original model."""
    effort = force_ranges(root)
    for act in root.findall("actuator"):
        root.remove(act)
    actuator = ET.SubElement(root, "actuator")
    for name in joint_names:
        lo, hi = effort[name]
        ET.SubElement(actuator, "general", {
            "name": name, "joint": name, "gaintype": "fixed", "gainprm": "1", "biastype": "affine",
            "biasprm": "0 0 0", "ctrllimited": "false", "forcelimited": "true", "forcerange": f"{lo!r} {hi!r}",
        })


def force_ranges(root: ET.Element) -> dict[str, tuple[float, float]]:
    """Each actuated joint's force limit as MuJoCo compiles the model (classes resolved): the joint's
    ``actuatorfrcrange`` where it has one, else its actuator's ``forcerange``."""
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    out = {}
    for j in range(m.njnt):
        if m.jnt_actfrclimited[j]:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            out[name] = (float(m.jnt_actfrcrange[j, 0]), float(m.jnt_actfrcrange[j, 1]))
    for a in range(m.nu):
        joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
        if joint not in out:
            out[joint] = (float(m.actuator_forcerange[a, 0]), float(m.actuator_forcerange[a, 1]))
    return out


def strip_visuals(root: ET.Element) -> None:
    """Drop a Menagerie model's meshes, its visual-class geoms (and their default's mesh), the compiler's mesh
    folder and the keyframes: what is left collides and has mass, and loads without the mesh files."""
    for asset in root.findall("asset"):
        for mesh in asset.findall("mesh"):
            asset.remove(mesh)
    for parent in root.iter():
        for g in [c for c in parent if c.tag == "geom" and c.get("class") == "visual"]:
            parent.remove(g)
    for default in root.iter("default"):
        if default.get("class") == "visual":
            geom = default.find("geom")
            if geom is not None and "mesh" in geom.attrib:
                del geom.attrib["mesh"]
    for comp in root.findall("compiler"):
        comp.attrib.pop("meshdir", None)
    for key in root.findall("keyframe"):
        root.remove(key)
