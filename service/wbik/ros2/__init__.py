"""``wbik ros2``: one wbik namespace presented to a ROS 2 graph, so that a ROS 2 robot driver, a teleop and
the usual viewers talk to wbik with no code of their own.

The node (rclpy) joins the service's Zenoh network as a client and a ROS 2 graph through whatever RMW
rclpy loads. It needs eclipse-zenoh, protobuf, numpy and rclpy with the message packages
(``pip install 'wbik[ros2]'``), not the IK core: the robot's joints, feet and URDF come from the
service's ``wbik/<ns>/info``.

=================  ===================================================================================
module             what it holds
=================  ===================================================================================
``topics``         the topic table: names (relative to the node's namespace), message types, QoS, what each does
``qos``            the QoS profiles of that table, as rclpy objects (imports rclpy)
``conversions``    plain functions between ROS 2 messages and wbik's protobuf messages; bad input raises
                   :class:`~wbik.ros2.conversions.RosInputError`
``node``           :class:`~wbik.ros2.node.RosBridge`: the subscriptions and publishers on both sides
``cli``            the ``wbik ros2`` command (registered by ``wbik_client.cli``; imports rclpy only when it runs)
=================  ===================================================================================
"""
