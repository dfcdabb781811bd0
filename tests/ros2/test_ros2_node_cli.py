"""`wbik ros2`'s mistakes where ROS 2 is installed: one line, the documented exit code, no traceback."""

from __future__ import annotations

import subprocess

from conftest import WBIK_ROS, free_port, start_serve


def ros2(env, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(WBIK_ROS), "ros2", *args], capture_output=True, text=True, timeout=timeout, env=env)


def one_line(out: subprocess.CompletedProcess, code: int, needle: str) -> None:
    assert out.returncode == code, out
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1 and needle in out.stderr, out.stderr


def test_no_router_is_exit_3(env):
    one_line(ros2(env, "--connect", f"tcp/127.0.0.1:{free_port()}"), 3, "no Zenoh router reachable")


def test_no_service_of_that_namespace_is_exit_3_after_the_wait(env, tmp_path):
    serve, ep = start_serve(env, tmp_path, "--no-stream")
    try:
        one_line(ros2(env, "--connect", ep, "--namespace", "nobody", "--wait", "1"), 3,
                 "no wbik service answers on wbik/nobody/info")
    finally:
        serve.stop()


def test_malformed_ros_arguments_are_exit_2(env):
    one_line(ros2(env, "--connect", f"tcp/127.0.0.1:{free_port()}", "--ros-args", "-r", "no-colon-here"), 2,
             "ROS 2 refused the arguments")
