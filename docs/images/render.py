"""Regenerate the README's pictures (``make images``): a 3D view of the Go1 walking in MuJoCo and a
``wbik plot`` figure of a closed-loop walk over Zenoh.

* ``walk.png``: the walking controller trotting the simulated Go1 at 0.3 m/s in process
  (``wbik.sim.lockstep.Lockstep``: the controller closed on the simulator's measurements), rendered
  by MuJoCo's offscreen renderer (``MUJOCO_GL=egl``) at four moments of a stride, side by side.
* ``plot-velocity.png``, ``plot-base.png``: ``wbik serve``, ``wbik sim`` and ``wbik walk`` as separate
  processes on a free loopback port (the loop closed over Zenoh), then ``wbik plot`` on the log.

    MUJOCO_GL=egl .venv/bin/python docs/images/render.py [OUT_DIR]
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from matplotlib import image as mpimg

from wbik.core import load_robot
from wbik.core.walking import BaseCommand, WalkingController
from wbik.sim import Simulation
from wbik.sim.lockstep import Lockstep

WBIK = str(Path(sys.executable).with_name("wbik"))


def render_walk(out: Path, width: int = 480, height: int = 400) -> None:
    sim = Simulation.for_robot("go1")
    loop = Lockstep(WalkingController(load_robot("go1")), sim)
    cmd = BaseCommand(vx=0.3)
    log = loop.run(3.0, cmd)  # into a steady trot
    assert not log.fell, "the robot fell while the pictures were taken"
    m, d = sim.mj_model, sim.mj_data
    m.vis.global_.offwidth, m.vis.global_.offheight = max(width, 640), max(height, 480)
    renderer = mujoco.Renderer(m, height, width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 1.25, 120.0, -18.0
    opt = mujoco.MjvOption()
    frames = []
    for _ in range(4):
        loop.run(0.125, cmd)  # a quarter of the trot's 0.5 s stride between frames
        cam.lookat[:] = sim.truth().base_position + np.array([0.0, 0.0, -0.08])
        renderer.update_scene(d, camera=cam, scene_option=opt)
        frames.append(renderer.render())
    renderer.close()
    gap = np.full((height, 6, 3), 255, dtype=np.uint8)
    strip = np.concatenate([x for f in frames for x in (f, gap)][:-1], axis=1)
    mpimg.imsave(out / "walk.png", strip)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def plot_walk(out: Path) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="wbik-images-"))
    ep = f"tcp/127.0.0.1:{free_port()}"
    log = tmp / "walk.mcap"
    serve = subprocess.Popen([WBIK, "serve", "--listen", ep, "--log", str(log), "--no-cpu-latency"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sim = None
    try:
        for _ in range(3):
            if "walking stream" in serve.stdout.readline():
                break
        sim = subprocess.Popen([WBIK, "sim", "--connect", ep, "--view", "none", "--no-cpu-latency"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(3.0)  # the loop closes on the first measurements
        walk = subprocess.run([WBIK, "walk", "--connect", ep, "--vx", "0.3", "--wz", "0.3", "--duration", "6"],
                              capture_output=True, text=True)
        print(walk.stdout.strip())
        if walk.returncode != 0:
            raise SystemExit(f"the walk failed: {walk.stderr.strip()}")
    finally:
        for p in (sim, serve):
            if p is not None:
                p.send_signal(signal.SIGINT)
                p.wait(30)
    plots = tmp / "plots"
    subprocess.run([WBIK, "plot", str(log), "-o", str(plots)], check=True)
    for name in ("velocity", "base"):
        shutil.copy(plots / f"{name}.png", out / f"plot-{name}.png")
    shutil.rmtree(tmp)


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    render_walk(out)
    plot_walk(out)
    print(f"pictures in {out}: walk.png, plot-velocity.png, plot-base.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
