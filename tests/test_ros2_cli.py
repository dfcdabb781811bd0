"""`wbik ros2` where ROS 2 is not installed (this environment, .venv: the rest of wbik needs no ROS), and the
README's ROS 2 topic table against the node's own (wbik.ros2.topics). The node itself is tested against a
real ROS 2 in tests/ros2/ (run by `make test` in .venv-ros2)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest

from helpers import README, USER_ENV, WBIK


def wbik(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([WBIK, *args], capture_output=True, text=True, timeout=60, env=USER_ENV)


def test_this_environment_has_no_ros():
    assert importlib.util.find_spec("rclpy") is None  # else the next test proves nothing


def test_without_rclpy_wbik_ros2_says_what_to_install_in_one_line_and_exits_4():
    out = wbik("ros2", "--connect", "tcp/127.0.0.1:1")
    assert out.returncode == 4, out
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1, out.stderr
    assert out.stderr.startswith("wbik ros2: error: ") and "rclpy" in out.stderr and "wbik[ros2]" in out.stderr


@pytest.mark.parametrize("argv, needle", [
    (["--odom-rate", "-1"], "odom rate"),
    (["--imu-timeout", "0"], "imu timeout"),
    (["--namespace", "a/b"], "not a valid key-expression chunk"),
    (["--urdf", "/nonexistent/robot.urdf"], "does not exist"),
    (["--wait", "nan"], "--wait"),
])
def test_a_bad_flag_is_exit_2_before_ros_is_needed(argv, needle):
    out = wbik("ros2", *argv)
    assert out.returncode == 2, out
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1 and needle in out.stderr, out.stderr


def test_wbik_ros2_is_listed_and_loads_no_ros_to_be_listed():
    out = wbik("--help")
    assert out.returncode == 0 and "ros2" in out.stdout
    code = ("import sys, wbik.ros2.cli, wbik.ros2.topics, wbik.ros2.conversions, wbik.ros2.options; "
            "print(any(m.split('.')[0] == 'rclpy' for m in sys.modules))")
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=USER_ENV, timeout=60)
    assert probe.stdout.strip() == "False", probe


def test_the_readme_topic_table_is_the_nodes():
    from wbik.ros2 import topics

    text = README.read_text()
    section = text[text.index("## ROS 2"):]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\| `([^`]+)` \| (in|out|service) \| `([^`]+)` \| ([^|]*) \|", line)
        if m:
            rows[(m.group(1), m.group(2))] = (m.group(3), m.group(4).strip())
    expected = {(t.name, t.direction): (t.type, topics.qos_text(t.qos) or "—") for t in topics.TOPICS}
    assert rows == expected
