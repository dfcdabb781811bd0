"""The simulator's ground truth, tick by tick, to a file: what the robot really did (``wbik sim --record``).

A :class:`TruthRecorder` keeps, at every control tick of the simulation, the time, the base's pose
and velocity, and each foot's position, contact and ground force, and writes them to a NumPy
``.npz`` file when closed (also when the simulator stops on a signal). Arrays, by name:

* ``t`` (n,): simulation time (s);
* ``position`` (n, 3), ``rpy`` (n, 3): the base in the world (m; roll, pitch, yaw in rad);
* ``velocity`` (n, 3): the base's linear velocity, world axes (m/s); ``yaw_rate`` (n,): rad/s;
* ``feet`` (n, n_feet, 3): foot frames (the centres of the foot spheres), world;
* ``contacts`` (n, n_feet): the ground touches the foot; ``foot_forces`` (n, n_feet, 3): its force (N);
* ``ground`` (n,): the terrain's height under the base; ``foot_radius``, ``feet_names``.

``wbik.sim.analysis`` turns such a record into velocity, drift, height, attitude and swing figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulation import Simulation


class TruthRecorder:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rows: dict[str, list] = {k: [] for k in ("t", "position", "rpy", "velocity", "yaw_rate", "feet",
                                                       "contacts", "foot_forces", "ground")}
        self._meta: dict[str, object] = {}
        self._closed = False

    def record(self, sim: Simulation) -> None:
        tr = sim.truth()
        r = self._rows
        r["t"].append(tr.time)
        r["position"].append(tr.base_position)
        r["rpy"].append(tr.rpy)
        r["velocity"].append(tr.base_linear_velocity)
        r["yaw_rate"].append(float(tr.base_angular_velocity[2]))
        r["feet"].append(tr.foot_positions)
        r["contacts"].append(tr.contacts)
        r["foot_forces"].append(tr.foot_forces)
        r["ground"].append(sim.terrain.height(float(tr.base_position[0]), float(tr.base_position[1])))
        if not self._meta:
            self._meta = {"foot_radius": sim.model.foot_radius, "feet_names": np.array(sim.model.feet)}

    def close(self) -> None:
        """Write the file (once; an empty record writes nothing)."""
        if self._closed or not self._rows["t"]:
            return
        self._closed = True
        arrays = {k: np.asarray(v) for k, v in self._rows.items()}
        np.savez_compressed(self.path, **arrays, **self._meta)
