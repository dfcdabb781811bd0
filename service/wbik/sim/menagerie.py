"""Load a MuJoCo Menagerie Go1 (``go1.xml``, text only) as a :class:`SimModel`, for cross-checks.

The product never needs it: wbik builds its own model from the URDF (:mod:`wbik.sim.mjcf`). This
loader exists so tests and benchmarks can run the same controller on a second, independently
made model (``tests/data/menagerie_go1``; users with network access may point it at the
``mujoco-menagerie`` package's copy).

What it changes in the file:

* removes the ``<mesh>`` assets and the geoms of class ``visual`` (the meshes are not shipped;
  collision uses the model's primitive geoms, so the dynamics are unchanged);
* sets the timestep to the simulator's (1 ms) and the integrator to ``implicitfast``; keeps the
  model's own friction cone (elliptic) and ``impratio`` (100), which belong to its contact model;
* adds a gyro and an accelerometer on its ``imu`` site (at the trunk origin, in trunk axes), a
  touch sensor per foot (on a site 5 mm larger than the foot sphere) and the ground of the terrain;
* motors: ``"servo"`` (default) keeps its position servos: kp 100 N·m/rad, the joints' own damping
  (2 N·m·s/rad, 1 at the hips' abduction) as the velocity term, force limits 23.7 / 35.55 N·m; a
  command's q is their setpoint and q̇, kp, kd, τ are ignored. ``"pd"`` replaces them with the
  simulator's (q, q̇, kp, kd, τ) motors (same force limits; the joints' damping stays).

Names: its joints carry the URDF's names (``FL_hip_joint`` …; it lists them FR, FL, RR, RL, the
mapping is by name), its trunk body is the URDF's base (the URDF's ``base`` → ``trunk`` joint is
the identity), its feet are the geoms and sites ``FL``, ``FR``, ``RL``, ``RR`` (spheres of radius
0.023 m centred 0.213 m down the calf, where the URDF's foot frames are).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from wbik.core.robot import load_robot
from wbik.core.walking.terrain import FlatTerrain, Terrain

from .mjcf import standing_configuration
from .model import TOUCH_MARGIN, SimModel, add_world, imu_sensors, pd_actuators, strip_visuals, to_string, touch_site
from .params import PhysicsParams


def menagerie_model(path: str | Path, terrain: Terrain | None = None, motors: str = "servo",
                    params: PhysicsParams | None = None) -> SimModel:
    """The Menagerie Go1 at ``path`` (its ``go1.xml``, or the folder holding it) on ``terrain``."""
    if motors not in ("servo", "pd"):
        raise ValueError(f"motors must be 'servo' or 'pd', got {motors!r}")
    path = Path(path)
    if path.is_dir():
        path = path / "go1.xml"
    terrain = terrain if terrain is not None else FlatTerrain()
    params = params or PhysicsParams()
    robot = load_robot("go1")
    root = ET.fromstring(path.read_text())
    strip_visuals(root)

    if motors == "pd":
        pd_actuators(root, robot.joint_names)
    feet_geoms = tuple(foot.split("_")[0] for foot in robot.feet)   # FL_foot → FL
    radius = 0.023
    for body in root.iter("body"):
        for g in body.findall("geom"):
            if g.get("name") in feet_geoms:
                ET.SubElement(body, "site", {"name": touch_site(g.get("name")), "pos": g.get("pos", "0 0 -0.213"),
                                             "size": repr(radius + TOUCH_MARGIN), "group": "5", "rgba": "0 0 0 0"})
    sensor = imu_sensors(root)
    for g in feet_geoms:
        ET.SubElement(sensor, "touch", {"name": touch_site(g), "site": touch_site(g)})
    error = add_world(root, terrain, params)
    return SimModel(
        name="menagerie_go1" + ("" if motors == "servo" else "_pd"),
        xml=to_string(root), joint_names=tuple(robot.joint_names),
        feet=tuple(robot.feet), foot_geoms=feet_geoms, foot_sites=feet_geoms, base_body="trunk", motors=motors,
        foot_radius=radius, terrain=terrain, params=params, q_stand=standing_configuration(robot, terrain, radius),
        terrain_max_error=error,
    )
