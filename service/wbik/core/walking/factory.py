"""Which walking controller a robot gets: the biped gait for two flat soles, the gaits of four legs otherwise.

:func:`make_controller` is what the streaming service calls; both controllers offer the same
surface (``tick``, ``check_command``, ``set_feet``, ``set_gait``, ``base``, ``scheduler``,
``base_target``, ``feedback``, ``q``). A biped (two feet whose soles :func:`~.soles.robot_soles`
finds: the G1, Talos, any URDF whose foot links carry a box or a plane of spheres) walks with
:class:`~.biped_controller.BipedController` and its per-robot options
(:func:`~.biped_controller.biped_options`); the quadrupeds' options (gait, stride, apex) do not
apply to it. Any other robot gets :class:`~.controller.WalkingController` (a robot with neither
four feet nor two soles stands and balances there).
"""

from __future__ import annotations

from ..robot import Robot
from .biped_controller import BipedController, BipedOptions, biped_options
from .controller import DEFAULT_APEX_HEIGHT, WalkingController, WalkingOptions
from .soles import robot_soles
from .terrain import Terrain

Controller = WalkingController | BipedController


def is_biped(robot: Robot) -> bool:
    """Two feet with flat soles: the robot walks with the biped gait."""
    if len(robot.feet) != 2 or not robot.floating:
        return False
    soles = robot_soles(robot)
    return soles is not None and len(soles) == 2


def make_controller(robot: Robot, terrain: Terrain | None = None, options: WalkingOptions | None = None,
                    biped: BipedOptions | None = None) -> Controller:
    """The walking controller of ``robot``: ``options`` for the quadrupeds' controller, ``biped`` for a biped's."""
    if is_biped(robot):
        return BipedController(robot, terrain, biped or biped_options(robot))
    return WalkingController(robot, terrain, options)


def walking_envelope(robot: Robot) -> str:
    """One line on what the robot's walking controller follows (``wbik info`` prints it)."""
    if is_biped(robot):
        o = biped_options(robot)
        t = o.timing
        return (f"biped gait (walk): {o.envelope.describe()}; steps of {t.step:.2f} s "
                f"({t.single_support:.2f} s single, {t.double_support:.2f} s double support)")
    if len(robot.feet) == 4:
        lim = WalkingOptions().limits
        apex = robot.swing_apex if robot.swing_apex is not None else DEFAULT_APEX_HEIGHT
        return (f"four-legged gaits (trot, walk, pace, bound): |vx| <= {lim.max_vx:g} m/s, |vy| <= {lim.max_vy:g} m/s, "
                f"|wz| <= {lim.max_wz:g} rad/s, scaled into each gait's envelope; swing apex {apex:g} m")
    if not robot.floating:
        return "fixed base: no walking"
    return f"{len(robot.feet)} feet: stands and balances, does not walk"
