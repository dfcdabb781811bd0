"""Robot models: a pinocchio model, its actuated joints, limits, feet and legs.

Robots come from three places:

* by name from the ``example-robot-data`` package (its URDFs; meshes ignored): the quadrupeds
  ``go1``, ``go2``, ``a1``, ``solo12``, ``anymal_c`` and the humanoids ``talos`` (talos_reduced)
  and ``g1`` (29 dof), all with a free-flyer root;
* from any URDF path (free-flyer root, feet guessed from frame names ending in ``foot``);
* built in: fixed-base planar arms ``planar2`` and ``planar3`` (links along x, revolute about z),
  made by :func:`planar2` / :func:`planar3` with any link lengths (by name: lengths 1.0).

Kinematics only: no geometry is built, so ``package://`` mesh paths never matter. Every actuated joint
must have one degree of freedom (revolute or prismatic, with limits).
"""

from __future__ import annotations

import fnmatch
import functools
import math
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

# Joint positions of a standing pose as (joint-name glob pattern, value); first match wins.
Stance = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class RobotSpec:
    """Where a named robot's URDF lives and which of its frames are feet."""

    name: str
    urdf: str  # path relative to example-robot-data's robots/ folder
    feet: tuple[str, ...]
    # Joint positions of the standing pose as (joint-name glob pattern, value); first match wins.
    # A bare suffix (no wildcard) matches names ending with it.
    stance: Stance = ()
    # The walking swing's clearance (m) measured to suit this robot in physics; None: the walking default
    swing_apex: float | None = None


# Named robots. Stances are bent-knee standing poses, chosen by hand inside each URDF's limits
# (tests/test_robots.py checks that each is inside its limits and not near a singularity).
SPECS: dict[str, RobotSpec] = {
    "go1": RobotSpec(
        "go1",
        "go1_description/urdf/go1.urdf",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        (("hip_joint", 0.0), ("thigh_joint", 0.9), ("calf_joint", -1.8)),
    ),
    "go2": RobotSpec(
        "go2",
        "go2_description/urdf/go2.urdf",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        (("hip_joint", 0.0), ("thigh_joint", 0.8), ("calf_joint", -1.5)),
    ),
    "a1": RobotSpec(
        "a1",
        "a1_description/urdf/a1.urdf",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        (("hip_joint", 0.0), ("thigh_joint", 0.9), ("calf_joint", -1.8)),
    ),
    "solo12": RobotSpec(
        "solo12",
        "solo_description/robots/solo12.urdf",
        ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"),
        (("*_HAA", 0.0), ("F?_HFE", 0.8), ("F?_KFE", -1.6), ("H?_HFE", -0.8), ("H?_KFE", 1.6)),
    ),
    "anymal_c": RobotSpec(
        "anymal_c",
        "anymal_c_simple_description/urdf/anymal.urdf",
        ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
        (("*_HAA", 0.0), ("?F_HFE", 0.4), ("?F_KFE", -0.8), ("?H_HFE", -0.4), ("?H_KFE", 0.8)),
        swing_apex=0.06,  # 8 cm: the walk gait's 0.2 s swings of its heavy legs throw it over at 5.5 s (the same)
    ),
    "talos": RobotSpec(
        "talos",
        "talos_data/robots/talos_reduced.urdf",
        ("left_sole_link", "right_sole_link"),
        (
            ("leg_*_3_joint", -0.41), ("leg_*_4_joint", 0.86), ("leg_*_5_joint", -0.45),
            ("arm_left_1_joint", 0.26), ("arm_left_2_joint", 0.17),
            ("arm_right_1_joint", -0.26), ("arm_right_2_joint", -0.17),
            ("arm_*_4_joint", -0.53), ("arm_*_7_joint", 0.1),
        ),
    ),
    "g1": RobotSpec(
        "g1",
        "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        ("left_ankle_roll_link", "right_ankle_roll_link"),
        (
            ("*_hip_pitch_joint", -0.3), ("*_knee_joint", 0.6), ("*_ankle_pitch_joint", -0.3),
            ("left_shoulder_roll_joint", 0.2), ("right_shoulder_roll_joint", -0.2), ("*_elbow_joint", 0.9),
        ),
    ),
}

# Built-in fixed-base arms: name → default link lengths.
PLANAR_DEFAULTS: dict[str, tuple[float, ...]] = {"planar2": (1.0, 1.0), "planar3": (1.0, 1.0, 1.0)}


@functools.cache
def _robots_dir() -> Path:
    """The ``robots/`` folder that the example-robot-data wheel installs (under cmeel.prefix/share)."""
    dist = metadata.distribution("example-robot-data")
    for f in dist.files or ():
        parts = Path(f).parts
        if "robots" in parts and parts[-1].endswith(".urdf"):
            path = Path(str(dist.locate_file(f)))
            return path.parents[len(parts) - parts.index("robots") - 2]
    raise FileNotFoundError("example-robot-data is installed but ships no URDF")


def package_dirs(urdf: str | Path) -> list[str]:
    """Where ``package://NAME/...`` mesh paths of ``urdf`` may resolve: the folders above it (a
    description package sits next to the others, e.g. example-robot-data's ``robots/``)."""
    return [str(p) for p in list(Path(urdf).resolve().parents)[:5]]


def robot_names() -> list[str]:
    """Every robot :func:`load_robot` knows by name."""
    return sorted(SPECS) + sorted(PLANAR_DEFAULTS)


@dataclass
class Robot:
    """A kinematic model, floating (free-flyer root) or fixed-base.

    Attributes mirror pinocchio's: ``nq`` (configuration size: 7 for the base pose + joints when
    ``floating``, else the joints only) and ``nv`` (tangent size: 6 + joints, or the joints).
    ``joint_names`` are the actuated one-dof joints, in model order; ``q_min``/``q_max`` and
    ``v_max`` are their URDF limits, indexed like ``joint_names``. ``legs`` maps each foot frame to
    the indices (into ``joint_names``) of the joints on its chain from the root. ``foot_axes`` are
    the world axes a foot can move along (x, y, z; only x, y for the planar arms): diagnostics use
    those rows of a foot's position Jacobian.
    """

    name: str
    model: pin.Model
    urdf_path: Path | None
    feet: tuple[str, ...]
    base_frame: str
    q_stand: np.ndarray
    floating: bool = True
    foot_axes: tuple[int, ...] = (0, 1, 2)
    urdf_xml: str | None = None  # the URDF text for built-in models (no file on disk)
    # Radius of the sphere a foot touches the ground with (the URDF's collision sphere centred on the
    # foot frame; 0 for flat soles and point feet): the foot frame is the sphere's centre, so a foot
    # on the ground has its frame this high above it.
    foot_radius: float = 0.0
    # The walking swing's clearance (m) suited to this robot (its RobotSpec); None: the walking default
    swing_apex: float | None = None
    joint_names: list[str] = field(init=False)
    idx_q: np.ndarray = field(init=False)  # configuration index of each actuated joint
    idx_v: np.ndarray = field(init=False)  # tangent index of each actuated joint
    q_min: np.ndarray = field(init=False)
    q_max: np.ndarray = field(init=False)
    v_max: np.ndarray = field(init=False)
    legs: dict[str, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        first = 2 if self.floating else 1  # 0 = universe, 1 = the free flyer when floating
        if self.floating and (m.njoints < 2 or m.joints[1].shortname() != "JointModelFreeFlyer"):
            raise ValueError(f"robot {self.name!r}: a floating robot needs a free-flyer root joint")
        names, iq, iv = [], [], []
        for jid in range(first, m.njoints):
            joint = m.joints[jid]
            if joint.nq != 1 or joint.nv != 1:
                raise ValueError(f"joint {m.names[jid]!r} has nq={joint.nq}, nv={joint.nv}; only one-dof "
                                 "joints are supported")
            names.append(m.names[jid])
            iq.append(joint.idx_q)
            iv.append(joint.idx_v)
        self.joint_names = names
        self.idx_q = np.array(iq, dtype=int)
        self.idx_v = np.array(iv, dtype=int)
        self.q_min = m.lowerPositionLimit[self.idx_q].copy()
        self.q_max = m.upperPositionLimit[self.idx_q].copy()
        self.v_max = m.velocityLimit[self.idx_v].copy()
        joint_index = {jid: k for k, jid in enumerate(range(first, m.njoints))}
        self.legs = {}
        for foot in self.feet:
            parent = m.frames[self.frame_id(foot)].parentJoint
            self.legs[foot] = np.array([joint_index[j] for j in m.supports[parent] if j in joint_index], dtype=int)
        self.frame_id(self.base_frame)

    @property
    def nq(self) -> int:
        nq: int = self.model.nq
        return nq

    @property
    def nv(self) -> int:
        nv: int = self.model.nv
        return nv

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def _frame_ids(self) -> dict[str, int]:
        """Frame name → id (memoised); -1 for a name several frames share (a joint and its body)."""
        ids = self.__dict__.get("_frame_ids_memo")
        if ids is None:
            ids = {}
            for i, f in enumerate(self.model.frames):
                ids[f.name] = -1 if f.name in ids else i
            self.__dict__["_frame_ids_memo"] = ids
        return ids

    def frame_id(self, frame: str) -> int:
        fid = self._frame_ids.get(frame)
        if fid is None:
            raise KeyError(f"robot {self.name!r} has no frame {frame!r}")
        return fid if fid >= 0 else self.model.getFrameId(frame)  # pinocchio's own answer (or error) for a shared name

    def has_frame(self, frame: str) -> bool:
        return frame in self._frame_ids

    def require_floating(self, what: str = "a base task") -> None:
        """Raise ValueError when the robot has a fixed base (it has no base pose to command)."""
        if not self.floating:
            raise ValueError(f"robot {self.name!r} has a fixed base: {what} is not possible")

    def leg_v(self, foot: str) -> np.ndarray:
        """Tangent indices of the joints that move ``foot`` (its leg's columns of a Jacobian)."""
        idx: np.ndarray = self.idx_v[self.legs[foot]]
        return idx

    def make_q(self, base_position: ArrayLike | None, base_quat_xyzw: ArrayLike | None,
               joints: ArrayLike) -> np.ndarray:
        """Assemble a configuration vector from a base pose and the actuated joint positions.

        A fixed-base robot has no base coordinates: the base arguments are ignored (pass None).
        """
        q = self.q_stand.copy()
        if self.floating:
            q[0:3] = base_position
            q[3:7] = base_quat_xyzw
        q[self.idx_q] = joints
        return q

    def joints_of(self, q: np.ndarray) -> np.ndarray:
        joints: np.ndarray = q[self.idx_q]
        return joints

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clamp the actuated joints into their limits and renormalise the base quaternion (if any)."""
        q = np.array(q, dtype=float)  # a copy
        sel = self.q_sel
        j = q[sel]  # a view when the joints are contiguous in q (every model here)
        np.minimum(np.maximum(j, self.q_min, out=j), self.q_max, out=j)
        if type(sel) is not slice:
            q[sel] = j
        if self.floating:
            quat = q[3:7]
            quat /= math.sqrt(float(quat.dot(quat)))
        return q

    @functools.cached_property
    def q_sel(self) -> slice | np.ndarray:
        """``idx_q`` as a slice when the joints are contiguous in q (so ``q[q_sel]`` is a view)."""
        return _as_slice(self.idx_q)

    @functools.cached_property
    def v_sel(self) -> slice | np.ndarray:
        """``idx_v`` as a slice when the joints are contiguous in the tangent (so ``dq[v_sel]`` is a view)."""
        return _as_slice(self.idx_v)

    def random_q(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """A configuration with the base at the standing pose and joints uniform within limits.

        ``margin`` (a fraction of each joint's range) keeps the joints away from their limits.
        """
        q = self.q_stand.copy()
        span = self.q_max - self.q_min
        q[self.idx_q] = self.q_min + margin * span + rng.random(self.n_joints) * (1 - 2 * margin) * span
        return q


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    contiguous = len(idx) > 0 and bool(np.all(np.diff(idx) == 1))
    return slice(int(idx[0]), int(idx[-1]) + 1) if contiguous else idx


def _matches(name: str, pattern: str) -> bool:
    if any(c in pattern for c in "*?["):
        return fnmatch.fnmatchcase(name, pattern)
    return name.endswith(pattern)


def _standing_q(model: pin.Model, spec_stance: Stance, feet: tuple[str, ...], floating: bool) -> np.ndarray:
    """Joints from the stance table (clipped to limits); a floating base is lifted so the lowest foot touches z = 0."""
    q: np.ndarray = pin.neutral(model)
    for jid in range(2 if floating else 1, model.njoints):
        name = model.names[jid]
        j = model.joints[jid]
        for pattern, value in spec_stance:
            if _matches(name, pattern):
                q[j.idx_q] = value
                break
        lo, hi = model.lowerPositionLimit[j.idx_q], model.upperPositionLimit[j.idx_q]
        q[j.idx_q] = min(max(q[j.idx_q], lo), hi)
    if feet and floating:
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        lowest = min(data.oMf[model.getFrameId(f)].translation[2] for f in feet)
        q[2] = -lowest
    return q


def foot_sphere_radius(urdf_text: str, feet: tuple[str, ...]) -> float:
    """The largest collision sphere centred on a foot link (the link named like the foot frame), or 0."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError:
        return 0.0
    radii = []
    for link in root.iter("link"):
        if link.get("name") not in feet:
            continue
        for col in link.iter("collision"):
            origin = col.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            sphere = col.find("geometry/sphere")
            if sphere is not None and max(abs(v) for v in xyz) < 1e-6:
                radii.append(float(sphere.get("radius", "0")))
    return max(radii, default=0.0)


def _build(name: str, urdf_path: Path, feet: tuple[str, ...], stance: Stance,
           swing_apex: float | None = None) -> Robot:
    model = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
    base_frame = model.frames[2].name if model.nframes > 2 else "root_joint"  # body frame of the root link
    q_stand = _standing_q(model, stance, feet, True)
    radius = foot_sphere_radius(Path(urdf_path).read_text(), feet)
    return Robot(name=name, model=model, urdf_path=urdf_path, feet=feet,
                 base_frame=base_frame, q_stand=q_stand, foot_radius=radius, swing_apex=swing_apex)


def _guess_feet(model: pin.Model) -> tuple[str, ...]:
    """Frames named like feet (``*foot``, ``*_FOOT``), for URDFs loaded by path."""
    return tuple(f.name for f in model.frames if f.name.lower().endswith("foot") and f.type == pin.FrameType.BODY)


def planar_urdf(lengths: tuple[float, ...], name: str) -> str:
    """URDF text of a fixed-base planar arm: revolute joints about z, links of ``lengths`` along x.

    Joint k (``joint{k}``, k = 1..n) sits at the end of link k−1; the frame ``tip`` is at the end of
    the last link. Joint limits are [−π, π] (so both singular elbows, q = 0 and q = π, are reachable),
    velocity limits 10 rad/s; each link is a thin rod of 1 kg (for the centre of mass).
    """
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    offset = 0.0
    for k, length in enumerate(lengths, start=1):
        link = f"link{k}"
        links.append(
            f'<link name="{link}"><inertial><origin xyz="{length / 2!r} 0 0"/><mass value="1.0"/>'
            f'<inertia ixx="1e-6" ixy="0" ixz="0" iyy="{length * length / 12!r}" iyz="0" '
            f'izz="{length * length / 12!r}"/></inertial></link>'
        )
        joints.append(
            f'<joint name="joint{k}" type="revolute"><parent link="{parent}"/><child link="{link}"/>'
            f'<origin xyz="{offset!r} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="{-math.pi!r}" upper="{math.pi!r}" velocity="10.0" effort="100.0"/></joint>'
        )
        parent, offset = link, length
    links.append('<link name="tip"/>')
    joints.append(f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="tip"/><origin '
                  f'xyz="{offset!r} 0 0"/></joint>')
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(links + joints) + "\n</robot>\n"


@functools.cache
def _planar(lengths: tuple[float, ...], name: str) -> Robot:
    if not lengths or any(not (math.isfinite(length) and length > 0) for length in lengths):
        raise ValueError(f"link lengths must be positive and finite, got {lengths!r}")
    xml = planar_urdf(lengths, name)
    model = pin.buildModelFromXML(xml)
    # A bent, non-singular elbow: q = (π/4, π/2) for two links.
    # Three or more links: every further joint at π/3.
    elbow = math.pi / 2 if len(lengths) == 2 else math.pi / 3
    q_stand = np.array([math.pi / 4] + [elbow] * (len(lengths) - 1))
    return Robot(name=name, model=model, urdf_path=None, feet=("tip",), base_frame="base", q_stand=q_stand,
                 floating=False, foot_axes=(0, 1), urdf_xml=xml)


def planar2(l1: float = 1.0, l2: float = 1.0) -> Robot:
    """Fixed-base planar 2-link arm: tip at (l1 cos q1 + l2 cos(q1+q2), l1 sin q1 + l2 sin(q1+q2), 0)."""
    return _planar((float(l1), float(l2)), "planar2")


def planar3(l1: float = 1.0, l2: float = 1.0, l3: float = 1.0) -> Robot:
    """Fixed-base planar 3-link arm: redundant for the tip's (x, y)."""
    return _planar((float(l1), float(l2), float(l3)), "planar3")


@functools.cache
def _load_cached(name_or_path: str, feet: tuple[str, ...] | None) -> Robot:
    if name_or_path in SPECS:
        spec = SPECS[name_or_path]
        return _build(spec.name, _robots_dir() / spec.urdf, feet or spec.feet, spec.stance, spec.swing_apex)
    if name_or_path in PLANAR_DEFAULTS:
        if feet and tuple(feet) != ("tip",):
            raise KeyError(f"robot {name_or_path!r} has one end effector, 'tip'")
        return _planar(PLANAR_DEFAULTS[name_or_path], name_or_path)
    path = Path(name_or_path)
    if path.suffix == ".urdf" and path.is_file():
        model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        return _build(model.name or path.stem, path, feet or _guess_feet(model), ())
    raise KeyError(f"unknown robot {name_or_path!r}: use one of {robot_names()} or a path to a .urdf file")


def load_robot(name_or_path: str, feet: tuple[str, ...] | None = None) -> Robot:
    """Load a robot by name (``go1``, ``planar2``, ...) or URDF path. Models are cached: treat them as read-only."""
    return _load_cached(str(name_or_path), tuple(feet) if feet else None)
