"""The centre of mass of a walking biped: a linear inverted pendulum over a ZMP kept in the supports.

With the CoM at constant height h above the ground and ω = √(g/h), the horizontal CoM c obeys
c̈ = ω²(c − p), p the ZMP (the centre of pressure of the ground's push). Its divergent component
of motion (DCM, the capture point) ξ = c + ċ/ω obeys ξ̇ = ω(ξ − p) and carries all the instability:
c converges to ξ by itself (ċ = ω(ξ − c)).

**Reference.** The plan is a sequence of phases, each a duration T and a ZMP moving linearly from
a to b (single support: constant at the stance sole's centre; double support: from one sole's
centre to the other's; a terminal phase of infinite duration standing still at its ZMP). Over
such a phase the DCM is known in closed form, so the reference is a backward recursion from the
end of the plan:

    ξ(t) = p(t) + ṗ/ω + (ξ_end − b − ṗ/ω)·e^{−ω(T − t)},   ṗ = (b − a)/T,   ξ_end = ξ at the next phase's start.

**Tracking.** Each tick the ZMP actually planned is the reference corrected by the DCM error,

    p = p_ref + (1 + k/ω)·(ξ − ξ_ref)        (so that ė = −k·e for e = ξ − ξ_ref),

then moved into the support polygon shrunk by ``margin``, and the CoM advances over dt with that
p held constant, exactly:

    c(t+dt) = p + (c − p)·cosh(ω dt) + (ċ/ω)·sinh(ω dt),   ċ(t+dt) = ω(c − p)·sinh(ω dt) + ċ·cosh(ω dt).

The planned ZMP is therefore inside the supports with the margin at every tick, whatever the
command does; a command change that moves future footsteps, or a measured DCM fed in place of
the plan's own (closed loop), only shifts p within them.

**Starting from rest.** A walk opens with a double support in which the ZMP goes from a point p₀
to the first stance sole. p₀ is chosen so that the reference DCM at that instant is the robot's
own (at rest, its CoM): with a = (1 − e^{ωT})/(ωT),

    p₀ = (ξ₀·e^{ωT} + (1 + a)·p₁ − ξ_T) / (a + e^{ωT}),

(:func:`start_zmp`), so the walk starts without a DCM error — the ZMP first moves away from the
stance foot, which pushes the CoM toward it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .soles import clamp_into


@dataclass
class ZmpPhase:
    """A stretch of the plan: ``duration`` (math.inf: the terminal stand) and the ZMP from ``start`` to ``end``."""

    duration: float
    start: np.ndarray
    end: np.ndarray


def dcm_at_start(phase: ZmpPhase, xi_end: np.ndarray, omega: float) -> np.ndarray:
    """ξ at the start of ``phase`` given ξ at its end (the recursion of the module docstring)."""
    return np.array(_start(phase, (float(xi_end[0]), float(xi_end[1])), omega))


def _start(phase: ZmpPhase, xi_end: tuple[float, float], omega: float) -> tuple[float, float]:
    """:func:`dcm_at_start` on plain floats (ten phases a tick: numpy's calls would cost more)."""
    (ax, ay), (bx, by) = phase.start.tolist(), phase.end.tolist()
    if math.isinf(phase.duration):
        return bx, by
    T = phase.duration
    vx, vy = (bx - ax) / (T * omega), (by - ay) / (T * omega)   # ṗ/ω
    e = math.exp(-omega * T)
    return ax + vx + (xi_end[0] - bx - vx) * e, ay + vy + (xi_end[1] - by - vy) * e


def _end_of_first(phases: Sequence[ZmpPhase], omega: float) -> tuple[float, float]:
    if not phases:
        raise ValueError("the plan has no phase")
    ex, ey = phases[-1].end.tolist()      # the plan ends standing still on its last ZMP
    xi: tuple[float, float] = (ex, ey)
    for ph in reversed(phases[1:]):
        xi = _start(ph, xi, omega)
    return xi


def phase_end_dcm(phases: Sequence[ZmpPhase], omega: float) -> np.ndarray:
    """ξ at the end of ``phases[0]`` (the start of the rest of the plan)."""
    return np.array(_end_of_first(phases, omega))


def reference(phases: Sequence[ZmpPhase], tau: float, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """(p_ref, ξ_ref) at time ``tau`` into ``phases[0]``."""
    ph = phases[0]
    if math.isinf(ph.duration):
        return ph.end.copy(), ph.end.copy()
    ex, ey = _end_of_first(phases, omega)
    (ax, ay), (bx, by) = ph.start.tolist(), ph.end.tolist()
    T = ph.duration
    tau = min(max(tau, 0.0), T)
    vx, vy = (bx - ax) / T, (by - ay) / T
    px, py = ax + vx * tau, ay + vy * tau
    e = math.exp(-omega * (T - tau))
    wx, wy = vx / omega, vy / omega
    return np.array((px, py)), np.array((px + wx + (ex - bx - wx) * e, py + wy + (ey - by - wy) * e))


def start_zmp(xi0: np.ndarray, p1: np.ndarray, xi_T: np.ndarray, T: float, omega: float) -> np.ndarray:
    """The ZMP p₀ at the start of a phase of duration T that ends at p₁ with DCM ξ_T, for which the
    reference DCM at the start is ``xi0`` (see the module docstring)."""
    e = math.exp(omega * T)
    a = (1.0 - e) / (omega * T)
    out: np.ndarray = (xi0 * e + (1.0 + a) * p1 - xi_T) / (a + e)
    return out


class LipmPlan:
    """The planned CoM (x, y) and its velocity, advanced each tick under a tracked, clamped ZMP."""

    def __init__(self, com_xy: np.ndarray, height: float, gain: float = 3.0, margin: float = 0.015,
                 gravity: float = 9.81):
        if not (height > 0 and math.isfinite(height)):
            raise ValueError(f"CoM height must be positive, got {height!r}")
        self.height = float(height)
        self.omega = math.sqrt(gravity / self.height)
        self.gain = float(gain)
        self.margin = float(margin)
        self.c = np.asarray(com_xy, dtype=float)[:2].copy()
        self.cd = np.zeros(2)
        self.zmp = self.c.copy()           # the ZMP of the last tick
        self.zmp_ref = self.c.copy()
        self.dcm_ref = self.c.copy()
        self.saturated = False             # the last ZMP was moved into the support

    @property
    def dcm(self) -> np.ndarray:
        out: np.ndarray = self.c + self.cd / self.omega
        return out

    def zmp_command(self, phases: Sequence[ZmpPhase], tau: float, support: np.ndarray,
                    dcm: np.ndarray | None = None) -> np.ndarray:
        """The ZMP to hold over the next tick: the tracking law with ``dcm`` (default the plan's own),
        inside ``support`` (the polygon, already shrunk by the margin)."""
        p_ref, xi_ref = reference(phases, tau, self.omega)
        return self.track(p_ref, xi_ref, support, dcm)

    def track(self, p_ref: np.ndarray, xi_ref: np.ndarray, support: np.ndarray,
              dcm: np.ndarray | None = None) -> np.ndarray:
        """:meth:`zmp_command` for a reference already evaluated."""
        xi = self.dcm if dcm is None else dcm
        p = p_ref + (1.0 + self.gain / self.omega) * (xi - xi_ref)
        clamped = clamp_into(p, support)
        self.saturated = bool(np.any(np.abs(clamped - p) > 1e-12))
        self.zmp_ref, self.dcm_ref, self.zmp = p_ref, xi_ref, clamped
        return clamped

    def advance(self, dt: float, p: np.ndarray) -> None:
        """Integrate the pendulum exactly over ``dt`` with the ZMP held at ``p``."""
        w = self.omega
        ch, sh = math.cosh(w * dt), math.sinh(w * dt)
        d = self.c - p
        self.c, self.cd = p + d * ch + self.cd * (sh / w), d * (w * sh) + self.cd * ch

    def reset(self, com_xy: np.ndarray, com_velocity: np.ndarray | None = None) -> None:
        self.c = np.asarray(com_xy, dtype=float)[:2].copy()
        self.cd = np.zeros(2) if com_velocity is None else np.asarray(com_velocity, dtype=float)[:2].copy()
