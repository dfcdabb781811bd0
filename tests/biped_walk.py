"""Measuring a kinematic biped walk: what the tests and the benchmark judge a walk on.

:func:`kinematic_walk` runs a :class:`~wbik.core.walking.biped_controller.BipedController`
open loop (the plan is the robot) and keeps every configuration; :func:`walk_metrics` then
measures, from those configurations alone (forward kinematics, not the controller's own reports):

- **slip**: how far a stance foot's frame moves while the plan has it on the ground (m);
- **the CoM's ZMP margin**: the ZMP the plan's pendulum gives the configurations' centre of mass,
  p = c_xy − (c_z + κ)·c̈_xy/(c̈_z + g) with c̈ by central differences (κ the legs' pivot the plan
  adds to the CoM's height, :mod:`wbik.core.walking.pivot`; 0: the cart-table), and its signed distance inside the
  support polygon of the soles on the ground at that tick (both ticks' supports: a central
  difference spans two ticks, a touch-down changes the support between them), the model's soles (the
  controller plans inside them shrunk by its ``sole_margin``);
- **the multibody ZMP margin**: the same with the rate of the centroidal angular momentum L̇
  (pinocchio's centroidal momentum of the configurations, finite differences), the ZMP of the
  whole body's motion: p_x −= L̇_y/(m(c̈_z + g)), p_y += L̇_x/(m(c̈_z + g)) — reported, not a target
  (the swinging legs' momentum is left to the closed loop);
- joints outside their limits, IK steps that failed, the planned ZMP's margin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wbik.core import load_robot
from wbik.core.walking import BaseCommand
from wbik.core.walking.biped_controller import BipedController, BipedOptions, biped_options
from wbik.core.walking.soles import margin, robot_soles, support_polygon


@dataclass
class KinematicWalk:
    controller: BipedController
    q: np.ndarray            # ticks × nq
    states: list
    tick_s: np.ndarray       # wall time of each tick
    dt: float


def kinematic_walk(robot: str, command: Callable[[float], BaseCommand | None], seconds: float, dt: float = 0.002,
                   options: BipedOptions | None = None) -> KinematicWalk:
    r = load_robot(robot)
    ctl = BipedController(r, options=options or biped_options(r))
    n = int(round(seconds / dt))
    qs, states, ticks = [], [], np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        s = ctl.tick(dt, command(k * dt))
        ticks[k] = time.perf_counter() - t0
        qs.append(s.q)
        states.append(s)
    return KinematicWalk(ctl, np.array(qs), states, ticks, dt)


@dataclass
class WalkMetrics:
    slip: float                     # m, largest stance-foot displacement
    com_zmp_margin: float           # m, smallest margin of the CoM's cart-table ZMP
    multibody_zmp_margin: float     # m, smallest margin of the whole body's ZMP
    multibody_zmp_margin_p01: float
    planned_zmp_margin: float       # m, smallest margin the plan reported
    outside_limits: int             # ticks with a joint outside its limits
    ik_failed: int
    distance: np.ndarray            # (x, y) the base travelled, world
    yaw: float                      # rad it turned


def walk_metrics(w: KinematicWalk, skip: int = 3) -> WalkMetrics:
    ctl, qs, states, dt = w.controller, w.q, w.states, w.dt
    r = ctl.robot
    m, d = r.model, r.model.createData()
    g = -float(m.gravity.linear[2])
    mass = float(pin.computeTotalMass(m))
    n = len(qs)
    com = np.empty((n, 3))
    feet = np.empty((n, 2, 3))
    yaw = np.empty((n, 2))
    fids = [r.frame_id(f) for f in r.feet]
    model_soles = robot_soles(r)   # the model's soles (robot.feet order), not the controller's shrunk ones
    for k, q in enumerate(qs):
        com[k] = pin.centerOfMass(m, d, q)
        pin.framesForwardKinematics(m, d, q)
        for i, f in enumerate(fids):
            M = d.oMf[f]
            feet[k, i], yaw[k, i] = M.translation, math.atan2(M.rotation[1, 0], M.rotation[0, 0])
    L = np.zeros((n, 3))
    for k in range(n - 1):
        v = pin.difference(m, qs[k], qs[k + 1]) / dt
        pin.computeCentroidalMomentum(m, d, qs[k], v)
        L[k] = d.hg.angular
    cdd = np.zeros_like(com)
    cdd[1:-1] = (com[2:] - 2 * com[1:-1] + com[:-2]) / dt**2
    Ld = np.zeros_like(L)
    Ld[1:-1] = (L[2:] - L[:-2]) / (2 * dt)
    den = cdd[:, 2] + g
    cart = com[:, :2] - com[:, 2:3] * cdd[:, :2] / den[:, None]
    ct = cart - ctl.leg_pivot * cdd[:, :2] / den[:, None]
    mb = cart + np.column_stack([-Ld[:, 1], Ld[:, 0]]) / (mass * den[:, None])
    m_ct, m_mb, slips = [], [], []
    anchor: list[np.ndarray | None] = [None, None]
    for k in range(skip, n - 2):
        s, nxt = states[k], states[k + 1]
        soles, poses = [], []
        for i in range(2):
            if s.contacts[i] or nxt.contacts[i]:
                soles.append(model_soles[i])
                poses.append((feet[k, i, 0], feet[k, i, 1], yaw[k, i]))
            if s.contacts[i]:
                if anchor[i] is None:
                    anchor[i] = feet[k, i].copy()
                slips.append(float(np.linalg.norm(feet[k, i] - anchor[i])))
            else:
                anchor[i] = None
        poly = support_polygon(soles, poses)
        m_ct.append(margin(ct[k], poly))
        m_mb.append(margin(mb[k], poly))
    j = qs[:, r.idx_q]
    outside = int(np.count_nonzero(((j < r.q_min - 1e-12) | (j > r.q_max + 1e-12)).any(axis=1)))
    q0, q1 = qs[0], qs[-1]
    yaw_turned = math.remainder(math.atan2(*_yaw_sc(q1)) - math.atan2(*_yaw_sc(q0)), math.tau)
    return WalkMetrics(max(slips, default=0.0), float(min(m_ct)), float(min(m_mb)), float(np.percentile(m_mb, 1)),
                       float(min(s.biped.zmp_margin for s in states)), outside,
                       int(sum(s.step.failed for s in states)), q1[:2] - q0[:2], yaw_turned)


def _yaw_sc(q: np.ndarray) -> tuple[float, float]:
    R = pin.Quaternion(q[3:7]).toRotationMatrix()
    return float(R[1, 0]), float(R[0, 0])
