"""The simulator's physical parameters: integration, joints, foot contact, motors.

Every number here is a choice the URDF does not make; each is stated with its reason.

Integration
    ``timestep`` 1 ms (1 kHz physics: the rate of a Go1's low-level motor interface, twice that of the
    Menagerie models' own 2 ms; at 0.5 ms the physics costs twice as much and the sideways trot drifted
    more: docs/walking-in-physics.md),
    ``implicitfast`` integration (the joint damping and the motors' velocity gain kd are integrated
    implicitly, so a stiff PD stays stable), pyramidal friction cones and MuJoCo's Newton solver.

Joints (per actuated joint)
    ``range`` from the URDF limits; ``damping`` (N·m·s/rad) and ``frictionloss`` (N·m, dry friction)
    from the URDF's ``<dynamics damping friction>`` (Go1: 0.01 and 0.2; zero where the URDF has
    none) unless set here; ``armature`` 0.01 kg·m², the reflected rotor inertia I_rotor·N² of a
    quadruped's gear motor (N ≈ 6–9; not in the URDFs, which carry the rotors as fixed masses only).

Foot contact (a sphere at each foot frame)
    ``foot_friction`` 0.8 (rubber on a floor; a stance foot slips only when |f_t| > 0.8 f_n),
    ``condim`` 3 (sliding friction only: a point-like ball foot has no useful torsional grip),
    ``solref`` (0.005 s, 1.0): a critically damped contact with a 5 ms time constant, ten physics
    steps, so it is resolved without ringing; ``solimp`` (0.9, 0.95, 0.001): MuJoCo's default
    impedance. Together they make a hard rubber foot: a standing Go1 sinks < 0.1 mm into the
    ground, so the feet stand where the kinematics put them (the contact the MuJoCo Menagerie
    model uses is much softer, solimp (0.015, 1, 0.031): its feet sink millimetres under load).
    The foot geoms have priority 1, so their parameters (not the ground's) define the contact.
    Other robot geoms (trunk, hips, thighs, calves, rotors: the URDF's primitives, less those
    under 5 mm such as the Go1's IMU board) collide with the ground with friction 0.5 and MuJoCo's
    default contact; the robot does not collide with itself. ``collision="feet"`` keeps the other
    geoms for the eye only (about 1.3× faster physics; a fallen trunk then sinks through the ground).

Motors (``general`` actuators, one per joint, run by MuJoCo at the physics rate)
    τ = clip(kp·(q_des − q) + kd·(q̇_des − q̇) + τ_ff, ±effort), effort the URDF limit: MuJoCo
    computes ``force = ctrl − kp·q − kd·q̇`` with ``ctrl = kp·q_des + kd·q̇_des + τ_ff`` and the
    gains written into ``actuator_biasprm`` at each command, then clips it to ``forcerange``.
    A command without gains uses ``default_kp`` 100 N·m/rad and ``default_kd`` 2 N·m·s/rad (the
    stiffness and damping of the Menagerie Go1's servos, so a position-only stream behaves alike
    on both models).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ContactParams:
    """Foot contact: a sphere of ``foot_radius`` centred on each foot frame."""

    foot_radius: float | None = None   # m; None: the URDF's own foot sphere, else DEFAULT_FOOT_RADIUS
    foot_friction: float = 0.8         # sliding friction coefficient
    condim: int = 3
    solref: tuple[float, float] = (0.005, 1.0)           # time constant (s), damping ratio
    solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)  # dmin, dmax, width (m)
    body_friction: float = 0.5         # trunk and leg links on the ground


DEFAULT_FOOT_RADIUS = 0.02  # m: the Go1's and A1's URDF foot spheres


@dataclass(frozen=True)
class JointParams:
    armature: float = 0.01              # kg·m², reflected rotor inertia
    damping: float | None = None        # N·m·s/rad; None: the URDF's
    frictionloss: float | None = None   # N·m; None: the URDF's


@dataclass(frozen=True)
class PhysicsParams:
    timestep: float = 0.001             # s (1 kHz)
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    joints: JointParams = field(default_factory=JointParams)
    contact: ContactParams = field(default_factory=ContactParams)
    collision: str = "urdf"             # "urdf": feet + the URDF's primitives; "feet": the feet only
    default_kp: float = 100.0           # N·m/rad, for commands without gains
    default_kd: float = 2.0             # N·m·s/rad

    def __post_init__(self) -> None:
        if not 0 < self.timestep <= 0.001:
            raise ValueError(f"physics timestep must be in (0, 1 ms] (motors run at ≥ 1 kHz), got {self.timestep!r}")
        if self.integrator not in ("euler", "implicit", "implicitfast", "rk4"):
            raise ValueError(f"unknown integrator {self.integrator!r}")
        if self.collision not in ("urdf", "feet"):
            raise ValueError(f"collision must be 'urdf' or 'feet', got {self.collision!r}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"unknown friction cone {self.cone!r}")
