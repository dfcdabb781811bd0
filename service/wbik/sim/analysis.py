"""What a walk in the simulator achieved, from its ground truth: the figures the benchmarks judge.

A :class:`Trace` holds the truth tick by tick (from a :class:`~wbik.sim.lockstep.LockstepLog` or a
``wbik sim --record`` file) and computes, over the last ``last`` seconds:

* :meth:`Trace.velocity_heading`: the mean (vx, vy, ωz) in the heading frame;
* :meth:`Trace.lateral_drift`: the sideways drift per ``per`` metres travelled along the command, across
  the line the walk started on (:meth:`Trace.heading_at`), and :meth:`Trace.heading_error`, the trunk's
  turn from that heading;
* :meth:`Trace.trunk_height`: the trunk above its feet (base z − the mean height of the foot
  centres in contact): what the controller's height command sets, whatever the ground's softness
  (Menagerie's Go1 sinks 17 mm into its soft contact);
* :meth:`Trace.attitude`: the roll and pitch, rms and at the end;
* :meth:`Trace.swing_apexes`: each swing's highest point above its lift-off height;
* :meth:`Trace.fell_at`: the first instant of a fall (trunk below ``FALL_HEIGHT`` above the ground,
  or |roll| or |pitch| beyond ``FALL_TILT``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: a fall: the trunk below this height above the ground, or |roll|, |pitch| beyond FALL_TILT
FALL_HEIGHT = 0.15
FALL_TILT = 0.6
#: a swing shorter than this is a bounce, not a step (s)
MIN_SWING = 0.05


@dataclass
class Trace:
    t: np.ndarray           # (n,) s
    position: np.ndarray    # (n, 3) base, world
    rpy: np.ndarray         # (n, 3)
    velocity: np.ndarray    # (n, 3) world
    yaw_rate: np.ndarray    # (n,)
    feet: np.ndarray        # (n, n_feet, 3) foot centres, world
    contacts: np.ndarray    # (n, n_feet) bool
    ground: np.ndarray      # (n,) terrain height under the base

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """A ``wbik sim --record`` file."""
        with np.load(path) as z:
            return cls(*(np.asarray(z[k]) for k in ("t", "position", "rpy", "velocity", "yaw_rate", "feet",
                                                       "contacts", "ground")))

    def window(self, last: float, skip_end: float = 0.0) -> np.ndarray:
        """The ticks of the last ``last`` seconds (before the final ``skip_end``)."""
        end = self.t[-1] - skip_end
        return (self.t >= end - last + 1e-9) & (self.t <= end + 1e-9)

    def between(self, start: float, end: float) -> Trace:
        """The part of the trace from ``start`` to ``end`` (s)."""
        w = (self.t >= start - 1e-9) & (self.t <= end + 1e-9)
        return Trace(*(getattr(self, k)[w] for k in ("t", "position", "rpy", "velocity", "yaw_rate", "feet",
                                                    "contacts", "ground")))

    def velocity_heading(self, last: float = 5.0) -> np.ndarray:
        """Mean achieved (vx, vy, ωz) in the heading frame over the last ``last`` seconds."""
        w = self.window(last)
        v, yaw = self.velocity[w], self.rpy[w][:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([(c * v[:, 0] + s * v[:, 1]).mean(), (-s * v[:, 0] + c * v[:, 1]).mean(),
                         self.yaw_rate[w].mean()])

    def heading_at(self, start: float, span: float = 0.25) -> float:
        """The heading (yaw, rad) before ``start``: the circular mean over the ``span`` seconds before it
        (the first sample when the trace starts then): the heading a walk starting then was told to keep."""
        w = (self.t >= start - span - 1e-9) & (self.t < start - 1e-9)
        yaw = self.rpy[w, 2] if w.any() else self.rpy[:1, 2]
        return float(np.angle(np.exp(1j * yaw).mean()))

    def lateral_drift(self, command_xy: tuple[float, float], last: float = 5.0, per: float = 5.0,
                      heading: float | None = None) -> float:
        """Sideways drift (m) per ``per`` metres travelled over the last ``last`` seconds: the net
        displacement of the base across the commanded line, scaled to ``per`` metres along it. The line
        is the command's direction in the frame of ``heading``, the heading the walk started in
        (:meth:`heading_at` the start; None: the window's mean heading). The path is judged, not the
        trunk's yaw (see :meth:`heading_error`): one sample of a trotting trunk's yaw rocks by ±0.5°,
        ±4 cm per 5 m. NaN when the command does not translate the base."""
        n = math.hypot(*command_xy)
        if n < 1e-6:
            return math.nan
        w = self.window(last)
        psi = float(np.angle(np.exp(1j * self.rpy[w, 2]).mean())) if heading is None else float(heading)
        c, s = math.cos(psi), math.sin(psi)
        u = np.array([c * command_xy[0] - s * command_xy[1], s * command_xy[0] + c * command_xy[1]]) / n
        p = self.position[w][:, :2]
        d = p[-1] - p[0]
        along = float(d @ u)
        across = float(abs(-u[1] * d[0] + u[0] * d[1]))
        return across * per / along if along > 1e-3 else math.inf

    def heading_error(self, heading: float, last: float = 5.0) -> float:
        """The mean yaw over the last ``last`` seconds minus ``heading`` (rad, wrapped): how far the trunk
        turned from the heading a walk without turning was told to keep."""
        yaw = self.rpy[self.window(last), 2]
        return float(np.angle(np.exp(1j * (yaw - heading)).mean()))

    def trunk_height(self, last: float = 1.0) -> float:
        """Mean height of the base above the centres of the feet in contact (m), over the last ``last`` s."""
        w = self.window(last)
        z, feet, down = self.position[w][:, 2], self.feet[w][:, :, 2], self.contacts[w]
        n = down.sum(axis=1)
        ok = n > 0
        return float(np.mean(z[ok] - (feet[ok] * down[ok]).sum(axis=1) / n[ok])) if ok.any() else math.nan

    def attitude(self, last: float = 5.0) -> tuple[float, float]:
        """(rms of roll and pitch over the last ``last`` s, the largest |roll|, |pitch| at the end)."""
        rp = self.rpy[self.window(last)][:, :2]
        return float(np.sqrt(np.mean(rp ** 2))), float(np.abs(self.rpy[-1, :2]).max())

    def swing_apexes(self, start: float = 0.0) -> np.ndarray:
        """The highest point of each swing after ``start`` above the foot's height at its lift-off (m)."""
        out = []
        t = self.t
        for k in range(self.contacts.shape[1]):
            up = ~self.contacts[:, k]
            edges = np.flatnonzero(np.diff(up.astype(int)))
            begins = [i + 1 for i in edges if up[i + 1]]
            for b in begins:
                e = b
                while e < len(up) and up[e]:
                    e += 1
                if e >= len(up) or t[b] < start or t[e - 1] - t[b] < MIN_SWING:
                    continue
                z = self.feet[b - 1:e + 1, k, 2]
                out.append(float(z.max() - z[0]))
        return np.array(out)

    def fell_at(self) -> float | None:
        """The first time the trunk was below FALL_HEIGHT above the ground or tilted beyond FALL_TILT."""
        bad = ((self.position[:, 2] - self.ground < FALL_HEIGHT) | (np.abs(self.rpy[:, 0]) > FALL_TILT)
               | (np.abs(self.rpy[:, 1]) > FALL_TILT))
        i = np.flatnonzero(bad)
        return float(self.t[i[0]]) if len(i) else None
