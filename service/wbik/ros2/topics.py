"""The ROS 2 interface of ``wbik ros2``: every topic and service, its type, QoS and meaning.

Names are relative, so they resolve in the node's namespace (``--ros-args -r __ns:=/go1`` puts them under
``/go1``) and each can be remapped (``--ros-args -r cmd_vel:=/teleop/cmd_vel``). The QoS rule: what the
node publishes is reliable (a reliable writer matches reliable and best-effort readers alike), what it
reads from sensors is best-effort (a best-effort reader matches both kinds of writers), commands are
reliable, ``robot_description`` is transient local as ``robot_state_publisher`` publishes it.

``joint_states`` is the robot driver's: the node reads it, unless ``--publish-joint-states`` is given (a
graph with no driver, e.g. with ``wbik sim`` behind the service); then the node publishes its setpoints
there for ``robot_state_publisher`` and reads nothing from it. It never reads and writes the same topic.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    name: str          # relative name; ``{foot}`` stands for each foot of the robot
    type: str          # ROS 2 interface type
    direction: str     # "in" (the node subscribes), "out" (publishes), "service"
    qos: str           # a key of wbik.ros2.qos.PROFILES ("" for a service)
    what: str


CMD_VEL = Topic("cmd_vel", "geometry_msgs/msg/Twist", "in", "command",
                "base velocity (linear.x, linear.y, angular.z; base frame) → `cmd/base`; publish at ≥ 10 Hz, the "
                "robot stops 0.5 s after the last one; `TwistStamped` with `--twist-stamped`")
FOOT_TARGET = Topic("feet/{foot}/target", "geometry_msgs/msg/PointStamped", "in", "command",
                    "one foot's target in `odom` → `cmd/feet`: the feet with a target younger than 0.5 s are lifted "
                    "there, the others stand")
JOINT_STATES_IN = Topic("joint_states", "sensor_msgs/msg/JointState", "in", "sensor",
                        "the robot's joints by name (every joint, any order) → `measured`, one RobotMeasurement each, "
                        "with the newest `imu`")
IMU = Topic("imu", "sensor_msgs/msg/Imu", "in", "sensor",
            "the base's IMU (in the base frame; covariance[0] = −1: not measured) → `measured`")
JOINT_COMMANDS = Topic("joint_commands", "sensor_msgs/msg/JointState", "out", "stream",
                       "the setpoints of every tick (`joints`): position, velocity, effort = feedforward torque (empty "
                       "in open loop); kp/kd are not carried")
ODOM = Topic("odom", "nav_msgs/msg/Odometry", "out", "stream",
             "the base in `odom`: the estimate in closed loop (covariance 0), the plan in open loop (covariance "
             "diagonal −1); twist in the base frame; at `--odom-rate`")
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", "out", "tf",
           "odom → base with each `odom` (only where tf2_msgs is importable; the links: robot_state_publisher)")
ROBOT_DESCRIPTION = Topic("robot_description", "std_msgs/msg/String", "out", "latched",
                          "the URDF the service loaded, once (late joiners get it)")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "out", "stream",
                    "1 Hz: the walking loop (OK open/closed, ERROR fallen with its reason) and the bridge (ROS "
                    "input received / refused per topic and why)")
JOINT_STATES_OUT = Topic("joint_states", "sensor_msgs/msg/JointState", "out", "stream",
                         "with `--publish-joint-states` only: the setpoints, for robot_state_publisher (no driver)")
RESUME = Topic("resume", "std_srvs/srv/Trigger", "service", "",
               "after a fall (diagnostics ERROR): stand again where the robot is (BaseCommand.resume)")

# The QoS profiles by key: (reliability, durability, keep-last depth); wbik.ros2.qos makes rclpy profiles of them.
QOS: dict[str, tuple[str, str, int]] = {
    "command": ("reliable", "volatile", 10),        # ROS 2's default profile
    "sensor": ("best effort", "volatile", 5),       # rclpy's qos_profile_sensor_data
    "stream": ("reliable", "volatile", 10),
    "latched": ("reliable", "transient local", 1),  # as robot_state_publisher's robot_description
    "tf": ("reliable", "volatile", 100),            # as tf2's TransformBroadcaster
}


def qos_text(key: str) -> str:
    """The profile ``key`` in words (the README's topic table), e.g. ``reliable, volatile, keep last 10``."""
    if not key:
        return ""
    reliability, durability, depth = QOS[key]
    return f"{reliability}, {durability}, keep last {depth}"


TOPICS: tuple[Topic, ...] = (CMD_VEL, FOOT_TARGET, JOINT_STATES_IN, IMU, JOINT_COMMANDS, ODOM, TF,
                             ROBOT_DESCRIPTION, DIAGNOSTICS, JOINT_STATES_OUT, RESUME)

ODOM_FRAME = "odom"
NODE_NAME = "wbik"


def foot_target(foot: str) -> str:
    return FOOT_TARGET.name.format(foot=foot)
