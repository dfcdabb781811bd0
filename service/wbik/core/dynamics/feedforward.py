"""Feedforward joint torques for the motors: gravity plus the stance-force distribution.

For a configuration q (base pose included: it sets the direction of gravity) and the feet in
contact, :meth:`Feedforward.compute` returns

    τ = g_joints(q) − Σ_i J_i,jointsᵀ f_i

where g(q) is pinocchio's generalised gravity (``computeGeneralizedGravity``; or the nonlinear
effects h(q, v) = C(q, v)v + g(q) with ``velocity_terms``), J_i the linear Jacobian of foot i in
world axes and f_i the force the ground exerts on it, distributed over the stance feet by the QP
of :mod:`.stance_forces` so that the base rows of the equations of motion hold:
Σ J_i,baseᵀ f_i = g_base(q) + w_extra. This is the static equilibrium of the floating base: with
those forces applied as external forces at the feet, the inverse dynamics rnea(q, 0, 0, f_ext)
have zero base rows and joint rows equal to τ. Swing feet carry no force.

``w_extra`` is what a feedback on the base asks of the contacts: an extra wrench (force F at the
centre of mass c, torque T, world axes) enters as its base generalised force
[Rᵀ F; Rᵀ T + c_b × Rᵀ F] (c_b = Rᵀ(c − p_base)), and a desired acceleration (a of the centre of
mass, α of the body, world) as the wrench (m·a, I_G·α) with I_G the centroidal composite inertia.

**Feet the plan puts down before the robot does.** ``applied`` (per foot, λ ∈ [0, 1]) is the share of
its distributed force a stance foot's torques apply: the QP balances the base over every planned
stance foot, then τ = g_joints − Σ λ_i J_i,jointsᵀ f_i. A foot still in the air at its planned
touch-down (λ = 0) is not driven into a ground it has not reached; the feet on the ground carry the
share the distribution gave them, not the whole weight (see :mod:`wbik.core.walking.landing_load`).

A QP that fails is reported in :class:`FeedforwardInfo` and τ falls back to the joints' gravity
g_joints(q) (flagged); τ is clipped to the URDF effort limits, the clipped joints counted.

**Flat soles.** A foot given ``contact_points`` (a k × 3 array in its frame: a sole's corners)
touches the ground at those points instead of its frame's origin: each corner j of stance foot i
carries a force f_ij in its friction cone, its Jacobian is the frame's linear one moved to the
corner, J_ij = J_i,lin − [R_i r_ij]× J_i,ang (world axes), and the balance reads
Σ J_ij,baseᵀ f_ij = g_base + w_extra. The corners' forces are a contact wrench whose centre of
pressure lies in the sole (f_n ≥ 0 at every corner), so a sole holds the moments two points
cannot (the feet's ``forces`` reported are each sole's net force).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..qp import QPError
from ..robot import Robot
from .friction_cone import DEFAULT_MU, contact_frame
from .gains import GainOptions, JointGains
from .stance_forces import StanceForceOptions, StanceForceQP

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class FeedforwardOptions:
    forces: StanceForceOptions = field(default_factory=lambda: StanceForceOptions(mu=DEFAULT_MU))
    gains: GainOptions = field(default_factory=GainOptions)
    velocity_terms: bool = False        # h(q, v) instead of g(q) (needs dq)
    balance_tolerance: float = 1e-4     # residual (share of the weight m·g) above which the stance is "unbalanced"


@dataclass
class FeedforwardInfo:
    status: str                    # "ok", "unbalanced", "no_stance" or "qp_failed"
    n_stance: int
    balanced: bool                 # the base rows hold to balance_tolerance
    force_residual: float          # ‖force rows of A f − b‖ (N)
    torque_residual: float         # ‖torque rows‖ (N·m, about the base origin)
    solver_called: bool            # the QP backend ran (False: the unconstrained minimiser was feasible)
    fallback: bool                 # τ is gravity-only for the joints (the QP failed)
    saturated: int = 0             # joints whose τ was clipped to the effort limit
    message: str = ""
    # with contact points (soles): each stance foot's points' forces in turn (world, N), k × 3
    contact_forces: np.ndarray | None = None


class HasNormal(Protocol):
    """A terrain: anything with ``normal(x, y)``, the unit surface normal there (world)."""

    def normal(self, x: float, y: float) -> ArrayLike: ...


# (tau, kp, kd, forces, info) of one tick
FeedforwardResult = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, FeedforwardInfo]


class Feedforward:
    """Per robot: its pinocchio Data and buffers, made once; :meth:`compute` per tick."""

    def __init__(self, robot: Robot, options: FeedforwardOptions | None = None,
                 contact_points: list[np.ndarray] | None = None):
        """``contact_points``: per foot (``robot.feet`` order) the points it touches the ground with,
        k × 3 in the foot frame (a sole's corners); None: every foot touches at its frame's origin."""
        robot.require_floating("a stance-force feedforward")
        self.robot = robot
        self.options = options or FeedforwardOptions()
        self.options.forces.validate()
        self.model = robot.model
        self.data = robot.model.createData()
        self.foot_ids = [robot.frame_id(f) for f in robot.feet]
        self.n_feet = len(self.foot_ids)
        self.mass = float(pin.computeTotalMass(robot.model))
        self.weight = self.mass * float(np.linalg.norm(robot.model.gravity.linear))
        # torque-row length scale: the feet's mean distance from the base in the standing pose
        d = robot.model.createData()
        pin.framesForwardKinematics(robot.model, d, robot.q_stand)
        base = d.oMf[robot.frame_id(robot.base_frame)].translation
        self.length = float(np.mean([np.linalg.norm(d.oMf[f].translation - base) for f in self.foot_ids])) or 1.0
        self.gains = JointGains(robot, self.options.gains)
        self.qp = StanceForceQP(self.weight, self.length, self.options.forces)
        effort = np.asarray(robot.model.effortLimit, dtype=float)[robot.idx_v]
        self.effort = np.where(np.isfinite(effort) & (effort > 0), effort, np.inf)
        self._neg_effort = -self.effort
        iv = robot.idx_v
        self._iv = slice(int(iv[0]), int(iv[-1]) + 1) if len(iv) and np.all(np.diff(iv) == 1) else iv
        self._zero_v = np.zeros(robot.nv)
        self._lower6 = np.tril_indices(6, -1)
        if contact_points is None:
            self.points: list[np.ndarray] | None = None
            n_points = self.n_feet
        else:
            if len(contact_points) != self.n_feet:
                raise ValueError(f"contact_points needs one array per foot ({self.n_feet})")
            self.points = [np.asarray(p, dtype=float).reshape(-1, 3) for p in contact_points]
            n_points = sum(len(p) for p in self.points)
        self._J = np.zeros((3 * n_points, robot.nv))   # stacked linear Jacobians of the stance contacts
        self._A = np.zeros((6, 3 * n_points))

    def compute(self, q: np.ndarray, dq: np.ndarray | None = None, contacts: Iterable[bool] | None = None,
                normals: HasNormal | ArrayLike | None = None, base_wrench_extra: np.ndarray | None = None,
                base_acceleration: np.ndarray | None = None,
                motion: tuple[np.ndarray, np.ndarray] | None = None,
                applied: Sequence[float] | np.ndarray | None = None) -> FeedforwardResult:
        """(tau, kp, kd, forces, info) for configuration ``q`` (nq) and ``contacts`` (``robot.feet`` order).

        ``dq`` (nv) is used only with ``velocity_terms``. ``motion`` = (v, a), both nv, when given:
        the torques of a whole planned motion (a swinging leg's inertia included) instead of
        gravity's. The contacts are asked for the base rows of rnea(q, v, a); with the forces the
        QP finds (inside the cones and the soles), the joints accelerate as planned and the base as
        those forces let it,

            a_b = M_bb⁻¹ (J_bᵀ f − h_b − M_bj a_j),   τ = M_jb a_b + M_jj a_j + h_j − J_jᵀ f,

        so τ is the dynamics' own even when the plan asks for more than the soles can give (τ from
        rnea's joint rows would then push a centre of pressure past a sole's edge).
        ``normals``: None (flat ground, +z), an
        n_feet × 3 array, or a terrain with ``normal(x, y)``. ``base_wrench_extra``: (F, T) world
        axes, F at the centre of mass; ``base_acceleration``: (a, α) world (with ``motion``, fold a
        desired acceleration into its a instead: it is the cheaper way). ``forces`` is
        n_feet × 3 (world, zero for swing feet). ``applied``: per foot (``robot.feet`` order) the share
        λ ∈ [0, 1] of its distributed force the torques apply (module docstring; None: all of it);
        ``forces`` are then the applied ones.
        """
        r, m, d = self.robot, self.model, self.data
        q = np.asarray(q, dtype=float)
        if q.shape != (r.nq,) or not math.isfinite(q.dot(q)):
            raise ValueError(f"q must be {r.nq} finite values")
        contacts = [True] * self.n_feet if contacts is None else [bool(c) for c in contacts]
        if len(contacts) != self.n_feet:
            raise ValueError(f"contacts has {len(contacts)} entries for {self.n_feet} feet")
        o = self.options
        base_rows: np.ndarray | None = None
        if motion is not None:
            v_m, a_m = (np.asarray(x, dtype=float) for x in motion)
            if v_m.shape != (r.nv,) or a_m.shape != (r.nv,) or not math.isfinite(v_m.dot(v_m) + a_m.dot(a_m)):
                raise ValueError(f"motion needs (v, a): {r.nv} finite values each")
            gen = pin.rnea(m, d, q, v_m, a_m).copy()
            base_rows = pin.crba(m, d, q)[:6].copy()   # M's base rows: pinocchio fills the upper triangle
            lower = self._lower6
            base_rows[:, :6][lower] = base_rows[:, :6].T[lower]
        elif o.velocity_terms:
            v = np.asarray(dq, dtype=float) if dq is not None else None
            if v is None or v.shape != (r.nv,) or not math.isfinite(v.dot(v)):
                raise ValueError(f"velocity_terms needs dq: {r.nv} finite values")
            gen = pin.nonLinearEffects(m, d, q, v)
        else:
            gen = pin.computeGeneralizedGravity(m, d, q)
        tau_g = gen[self._iv].copy()
        stance = [i for i, c in enumerate(contacts) if c]
        k = len(stance)
        forces = np.zeros((self.n_feet, 3))
        kp, kd = self.gains(contacts)
        if k == 0:
            info = FeedforwardInfo("no_stance", 0, False, 0.0, 0.0, False, False,
                                   message="no foot in contact: gravity of the legs only")
            return self._finish(tau_g, kp, kd, forces, info)
        b = gen[:6].copy()
        pin.computeJointJacobians(m, d, q)
        owner = self._contact_rows(stance)
        nc = len(owner)
        J = self._J[:3 * nc]
        A = self._A[:, :3 * nc]
        A[:] = J[:, :6].T
        if base_wrench_extra is not None or base_acceleration is not None:
            b += self._extra(q, base_wrench_extra, base_acceleration)
        frames = self._frames(stance, normals)
        if self.points is not None:
            frames = [frames[j] for j in owner]
        try:
            res = self.qp.solve(A, b, frames)
        except QPError as exc:
            info = FeedforwardInfo("qp_failed", k, False, math.nan, math.nan, True, True,
                                   message=f"stance-force QP failed, gravity-only feedforward: {exc}")
            return self._finish(tau_g, kp, kd, forces, info)
        if applied is not None:
            lam = [float(x) for x in applied]  # plain floats: four feet cost less than numpy's per-call overhead
            if len(lam) != self.n_feet or not (min(lam) >= 0.0 and max(lam) <= 1.0):
                raise ValueError(f"applied must be {self.n_feet} shares in [0, 1]")
            owners = stance if self.points is None else [stance[j] for j in owner]
            res.forces *= np.array([lam[i] for i in owners])[:, None]
        if base_rows is not None:
            tau = self._consistent(base_rows, gen, J.T.dot(res.forces.reshape(-1)))
        else:
            tau = tau_g - J[:, self._iv].T.dot(res.forces.reshape(-1))
        if self.points is None:
            forces[stance] = res.forces
        else:
            np.add.at(forces, [stance[j] for j in owner], res.forces)
        e = res.residual
        fr, tr = math.sqrt(e[:3].dot(e[:3])), math.sqrt(e[3:].dot(e[3:]))
        balanced = max(fr, tr / self.length) <= o.balance_tolerance * self.weight
        info = FeedforwardInfo("ok" if balanced else "unbalanced", k, balanced, fr, tr, res.solver_called, False,
                               message="" if balanced else "no distribution inside the friction cones balances the "
                                                           "base; the closest one is used",
                               contact_forces=None if self.points is None else res.forces.copy())
        return self._finish(tau, kp, kd, forces, info)

    def _consistent(self, base_rows: np.ndarray, gen: np.ndarray, contact: np.ndarray) -> np.ndarray:
        """τ for the planned joint accelerations with the contacts' generalised force ``contact`` = Jᵀf
        fixed, the base accelerating as they let it (see :meth:`compute`): with ``gen`` = rnea(q, v, a)
        and ``base_rows`` = M[:6] (both at the configuration), the base's acceleration differs from the
        plan's by Δa_b = M_bb⁻¹(Jᵀf − rnea)_b, and τ = rnea_j + M_jb Δa_b − (Jᵀf)_j."""
        iv = self._iv
        da_b = np.linalg.solve(base_rows[:, :6], contact[:6] - gen[:6])
        tau: np.ndarray = gen[iv] + da_b.dot(base_rows[:, iv]) - contact[iv]
        return tau

    def _contact_rows(self, stance: list[int]) -> list[int]:
        """Fill the stacked Jacobians of the stance contacts (``self._J``, after computeJointJacobians);
        returns, per contact, the index into ``stance`` of its foot."""
        m, d, J = self.model, self.data, self._J
        if self.points is None:
            for j, i in enumerate(stance):
                J[3 * j:3 * j + 3] = pin.getFrameJacobian(m, d, self.foot_ids[i], _LWA)[:3]
            return list(range(len(stance)))
        owner: list[int] = []
        row = 0
        for j, i in enumerate(stance):
            Jf = pin.getFrameJacobian(m, d, self.foot_ids[i], _LWA)
            R = pin.updateFramePlacement(m, d, self.foot_ids[i]).rotation
            r = self.points[i].dot(R.T)                # R r_ij, world axes (k × 3)
            lin, ang = Jf[:3], Jf[3:]
            k = len(r)
            # J_lin − [r]× J_ang for every point at once: ([r]× J)_a = r_b J_c − r_c J_b over (a, b, c) cyclic
            blk = J[row:row + 3 * k].reshape(k, 3, -1)
            blk[:] = lin
            blk[:, 0] -= r[:, 1, None] * ang[2] - r[:, 2, None] * ang[1]
            blk[:, 1] -= r[:, 2, None] * ang[0] - r[:, 0, None] * ang[2]
            blk[:, 2] -= r[:, 0, None] * ang[1] - r[:, 1, None] * ang[0]
            row += 3 * k
            owner.extend([j] * k)
        return owner

    def _finish(self, tau: np.ndarray, kp: np.ndarray, kd: np.ndarray, forces: np.ndarray,
                info: FeedforwardInfo) -> FeedforwardResult:
        clipped = np.minimum(np.maximum(tau, self._neg_effort), self.effort)  # np.clip, at half its cost
        info.saturated = int(np.count_nonzero(clipped != tau))
        return clipped, kp, kd, forces, info

    def _frames(self, stance: list[int], normals: HasNormal | ArrayLike | None) -> list[np.ndarray | None]:
        """Contact frame C_i of each stance foot (None: flat ground, C = I)."""
        if normals is None:
            return [None] * len(stance)
        fn = getattr(normals, "normal", None)
        if fn is not None:
            out: list[np.ndarray | None] = []
            for i in stance:
                p = pin.updateFramePlacement(self.model, self.data, self.foot_ids[i]).translation
                out.append(contact_frame(fn(float(p[0]), float(p[1]))))
            return out
        n = np.asarray(normals, dtype=float)
        if n.shape != (self.n_feet, 3):
            raise ValueError(f"normals must be {self.n_feet} × 3, got shape {n.shape}")
        return [contact_frame(n[i]) for i in stance]

    def _extra(self, q: np.ndarray, wrench: ArrayLike | None, accel: ArrayLike | None) -> np.ndarray:
        """Base generalised force of the extra wrench (F at the CoM, T) and of (m·a, I_G·α)."""
        m, d = self.model, self.data
        F = np.zeros(3)
        T = np.zeros(3)
        if wrench is not None:
            w = np.asarray(wrench, dtype=float)
            if w.shape != (6,) or not np.all(np.isfinite(w)):
                raise ValueError("base_wrench_extra must be 6 finite values (force, torque; world)")
            F += w[:3]
            T += w[3:]
        if accel is not None:
            a = np.asarray(accel, dtype=float)
            if a.shape != (6,) or not np.all(np.isfinite(a)):
                raise ValueError("base_acceleration must be 6 finite values (linear, angular; world)")
            pin.ccrba(m, d, q, self._zero_v)
            F += self.mass * a[:3]
            T += d.Ig.inertia.dot(a[3:])
        com = pin.centerOfMass(m, d, q, False)
        R = pin.Quaternion(q[3:7]).toRotationMatrix()
        Fb = R.T.dot(F)
        cb = R.T.dot(com - q[0:3])
        # cb × Fb, written out (np.cross has a large overhead on 3-vectors)
        cross = (cb[1] * Fb[2] - cb[2] * Fb[1], cb[2] * Fb[0] - cb[0] * Fb[2], cb[0] * Fb[1] - cb[1] * Fb[0])
        return np.concatenate([Fb, R.T.dot(T) + np.array(cross)])
