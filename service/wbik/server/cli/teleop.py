"""``wbik teleop``: drive the walking stream from the keyboard (curses).

Keys: ↑/↓ forward/back, ←/→ sideways, a/d (or ,/.) rotate left/right, g next gait, 1–4 trot/walk/
pace/bound, space stop (zero velocity), s stand, +/- body height, q or Esc quit. The current command
is re-published at ``--rate`` Hz (so the service's command timeout never fires while teleop runs);
on exit a stop is sent. The screen shows the command and the robot's state from ``wbik/<ns>/state``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace

from wbik.core.walking import BaseCommand

GAIT_CYCLE = ("trot", "walk", "pace", "bound")
BIPED_GAITS = ("walk",)   # a biped's stream (its state reports a support phase) walks, or stands


@dataclass(frozen=True)
class TeleopState:
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    height: float | None = None
    gait: str | None = None   # None: the service's own (trot for four legs, walk for two) until one is picked
    standing: bool = False
    quit: bool = False

    def command(self) -> BaseCommand:
        return BaseCommand(self.vx, self.vy, self.wz, self.height, gait="stand" if self.standing else self.gait)


STEP_V, STEP_W, STEP_H = 0.1, 0.2, 0.01
MAX_V, MAX_W = 1.0, 1.5


def _clamp(v: float, lim: float) -> float:
    return round(min(max(v, -lim), lim), 6)


def apply_key(s: TeleopState, key: str, stand_height: float = 0.265,
              gaits: tuple[str, ...] = GAIT_CYCLE) -> TeleopState:
    """The new teleop state after one key (names as curses reports them: KEY_UP, ' ', 'g', ...).
    ``stand_height``: the base height +/- start from while no height was asked (the robot's, from its
    state); ``gaits``: the ones g and 1-4 pick from (a biped's: walk only)."""
    moving = replace(s, standing=False)
    if key == "KEY_UP":
        return replace(moving, vx=_clamp(s.vx + STEP_V, MAX_V))
    if key == "KEY_DOWN":
        return replace(moving, vx=_clamp(s.vx - STEP_V, MAX_V))
    if key == "KEY_LEFT":
        return replace(moving, vy=_clamp(s.vy + STEP_V, MAX_V))
    if key == "KEY_RIGHT":
        return replace(moving, vy=_clamp(s.vy - STEP_V, MAX_V))
    if key in ("a", ","):
        return replace(moving, wz=_clamp(s.wz + STEP_W, MAX_W))
    if key in ("d", "."):
        return replace(moving, wz=_clamp(s.wz - STEP_W, MAX_W))
    if key == "g":
        i = gaits.index(s.gait) if s.gait in gaits else -1
        return replace(s, gait=gaits[(i + 1) % len(gaits)])
    if key in ("1", "2", "3", "4"):
        return replace(s, gait=gaits[int(key) - 1]) if int(key) <= len(gaits) else s
    if key == " ":   # a biped named "walk" would step in place: stopping hands the gait back to the service
        return replace(s, vx=0.0, vy=0.0, wz=0.0, gait=None if gaits == BIPED_GAITS else s.gait)
    if key == "s":
        return replace(s, vx=0.0, vy=0.0, wz=0.0, standing=True)
    if key in ("+", "="):
        return replace(s, height=round((s.height or stand_height) + STEP_H, 6))
    if key in ("-", "_"):
        return replace(s, height=round((s.height or stand_height) - STEP_H, 6))
    if key in ("q", "\x1b"):
        return replace(s, quit=True)
    return s


HELP = ("↑/↓ forward/back  ←/→ sideways  a/d rotate  g gait  1-4 trot/walk/pace/bound (a biped: walk)  space stop  "
        "s stand  +/- height  q quit")


def status_lines(s: TeleopState, state) -> list[str]:
    gait = "stand" if s.standing else s.gait or "default"
    lines = [HELP, "",
             f"command: vx {s.vx:+.2f} m/s  vy {s.vy:+.2f} m/s  wz {s.wz:+.2f} rad/s  height "
             f"{s.height if s.height is not None else 'default'}  gait {gait}"]
    if state is None:
        lines.append("robot: no state yet (is `wbik serve` running with the stream on?)")
    else:
        p, v = state.base.position, state.base_velocity
        lines.append(f"robot: gait {state.gait}{' → ' + state.pending_gait if state.pending_gait else ''}  base "
                     f"({p.x:+.2f}, {p.y:+.2f}, {p.z:.3f})  v ({v.x:+.2f}, {v.y:+.2f}, {v.z:+.2f})")
        lines.append("feet:  " + "  ".join(f"{f.frame} {'down' if f.contact else 'swing'}" for f in state.feet))
        t = state.timing
        lines.append(f"loop:  tick {state.tick}  compute {t.compute * 1e6:.0f} µs  missed "
                     f"{t.missed_total}/{t.ticks_total}  rejected {state.rejected_commands}")
    return lines


def _robot_keys(state) -> tuple[float, tuple[str, ...]]:
    """(stand_height, gaits) for :func:`apply_key` from the robot's latest state: its base's height
    target (the height above flat ground; on a terrain, plus the ground's height there), and a biped's
    gaits when the state reports a support phase (the Go1's before any state)."""
    if state is None:
        return 0.265, GAIT_CYCLE
    return state.base.position.z, BIPED_GAITS if state.support else GAIT_CYCLE


def _loop(screen, pub, rate: float) -> None:
    import curses

    curses.curs_set(0)
    screen.nodelay(True)
    screen.keypad(True)
    s = TeleopState()
    period = 1.0 / rate
    next_t = time.monotonic()
    while not s.quit:
        while True:
            try:
                key = screen.getkey()
            except curses.error:
                break
            s = apply_key(s, key, *_robot_keys(pub.latest()))
        pub.send(s.command())
        screen.erase()
        for i, line in enumerate(status_lines(s, pub.latest())):
            try:
                screen.addstr(i, 0, line[: max(1, curses.COLS - 1)])
            except curses.error:
                pass
        screen.refresh()
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))


def cmd_teleop(args) -> int:
    import curses

    from wbik_client.cli_support import CliError, namespace_of, open_session

    from .walk import CommandPublisher

    if not sys.stdin.isatty():
        raise CliError("wbik teleop needs a terminal (use `wbik walk` for scripts)")
    ns = namespace_of(args)
    with open_session(args) as session, CommandPublisher(ns, session=session) as pub:
        try:
            curses.wrapper(_loop, pub, args.rate)
        except KeyboardInterrupt:
            pass
        finally:
            for _ in range(3):
                pub.send(BaseCommand(gait="stand"))
                time.sleep(0.02)
    return 0


def add_parser(sub) -> None:
    from wbik_client.cli_support import session_args

    p = sub.add_parser("teleop", help="drive the walking stream from the keyboard")
    p.add_argument("--robot", default="go1")
    p.add_argument("--namespace", help="wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--rate", type=float, default=20.0, help="commands per second (default 20)")
    session_args(p)
    p.set_defaults(func=cmd_teleop)
