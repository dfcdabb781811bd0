"""Load MuJoCo Menagerie's Unitree G1 (``scene_mjx.xml`` + ``g1_mjx.xml``) as a :class:`SimModel`, for cross-checks.

The product never needs it: wbik builds its own G1 from the URDF (:mod:`wbik.sim.mjcf`, flat
boxes for soles). This loader lets tests and benchmarks run the same biped controller on a second,
independently made model (``tests/data/menagerie_g1``): its own inertias and armatures, joint
friction (0.1 N·m), its feet as three capsules each touching the floor through explicit contact
pairs (solref 0.008 s, friction 1), its body colliders.

What it changes:

* removes what a mesh would need (``<mesh>`` assets, geoms of class ``visual``) and the keyframes;
* sets the timestep to the simulator's (1 ms), the integrator to ``implicitfast``, gravity, and
  drops the MJX solver budget (``iterations``/``ls_iterations`` 5/8, set for batched GPU rollouts)
  for MuJoCo's defaults;
* keeps its floor (the contact pairs name it): flat ground only;
* adds a site ``imu`` at the pelvis origin with a gyro and an accelerometer (the controller's IMU
  convention; the model's own IMU sites stay), a site at each foot frame (``left_ankle_roll_link``,
  ``right_ankle_roll_link``, the URDF's foot frames: the bodies of the same name) and a touch sensor
  per foot on a box around its three capsules;
* motors: ``"pd"`` (default) replaces its position servos (kp 75, 20 at the ankles and wrists)
  with the simulator's (q, q̇, kp, kd, τ) motors, force limits from its ``actuatorfrcrange``;
  ``"servo"`` keeps them (a command's q only).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from wbik.core.robot import load_robot
from wbik.core.walking.terrain import FlatTerrain, Terrain

from .mjcf import standing_configuration
from .model import IMU_SITE, TOUCH_MARGIN, SimModel, imu_sensors, pd_actuators, strip_visuals, to_string, touch_site
from .params import PhysicsParams

FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
# per foot, the capsules the scene's contact pairs put on the floor
FOOT_GEOMS = (("left_foot1_collision", "left_foot2_collision", "left_foot3_collision"),
              ("right_foot1_collision", "right_foot2_collision", "right_foot3_collision"))
SOLE_DEPTH = 0.035          # m: the capsules' lowest points below the ankle-roll frame
TOUCH_BOX = ((0.0375, 0.0, -0.03), (0.085, 0.04, 0.012))   # centre and half sizes of the touch box, foot frame


def menagerie_g1_model(path: str | Path, terrain: Terrain | None = None, motors: str = "pd",
                       params: PhysicsParams | None = None) -> SimModel:
    """The Menagerie G1 in the folder ``path`` (its ``scene_mjx.xml`` and ``g1_mjx.xml``)."""
    if motors not in ("servo", "pd"):
        raise ValueError(f"motors must be 'servo' or 'pd', got {motors!r}")
    terrain = terrain if terrain is not None else FlatTerrain()
    if not isinstance(terrain, FlatTerrain) or terrain.z0 != 0.0:
        raise ValueError("the Menagerie G1 stands on its own floor: flat terrain at z = 0 only")
    params = params or PhysicsParams()
    folder = Path(path)
    root = ET.fromstring((folder / "g1_mjx.xml").read_text())
    scene = ET.fromstring((folder / "scene_mjx.xml").read_text())
    robot = load_robot("g1")

    strip_visuals(root)
    opt = root.find("option")
    if opt is None:
        opt = ET.SubElement(root, "option")
    for k in ("iterations", "ls_iterations"):
        opt.attrib.pop(k, None)
    opt.attrib.update(timestep=repr(params.timestep), integrator=params.integrator, gravity="0 0 -9.81")

    # the scene: its floor, its contact pairs, its assets and visual (no keyframes: ours are set at reset)
    world = root.find("worldbody")
    for el in scene:
        if el.tag in ("asset", "visual", "statistic"):
            root.insert(1, el)
        elif el.tag == "worldbody":
            for child in el:
                world.insert(0, child)
        elif el.tag == "contact":
            root.append(el)

    bodies = {b.get("name"): b for b in root.iter("body")}
    ET.SubElement(bodies["pelvis"], "site", {"name": IMU_SITE, "pos": "0 0 0", "size": "0.01", "group": "4"})
    (cx, cy, cz), (hx, hy, hz) = TOUCH_BOX
    for foot in FEET:
        ET.SubElement(bodies[foot], "site", {"name": foot, "pos": "0 0 0", "size": "0.01", "group": "4"})
        ET.SubElement(bodies[foot], "site", {
            "name": touch_site(foot), "type": "box", "pos": f"{cx!r} {cy!r} {cz!r}",
            "size": f"{hx + TOUCH_MARGIN!r} {hy + TOUCH_MARGIN!r} {hz + TOUCH_MARGIN!r}", "group": "5",
            "rgba": "0 0 0 0"})
    sensor = imu_sensors(root)
    for foot in FEET:
        ET.SubElement(sensor, "touch", {"name": touch_site(foot), "site": touch_site(foot)})

    if motors == "pd":
        pd_actuators(root, robot.joint_names)
    return SimModel(
        name="menagerie_g1" + ("" if motors == "pd" else "_servo"), xml=to_string(root),
        joint_names=tuple(robot.joint_names), feet=FEET, foot_geoms=FOOT_GEOMS, foot_sites=FEET,
        base_body="pelvis", motors=motors, foot_radius=SOLE_DEPTH, terrain=terrain, params=params,
        q_stand=standing_configuration(robot, terrain, SOLE_DEPTH),
    )
