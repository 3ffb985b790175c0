"""The shipped demo: the demo bag played in a loop, lifter_node on it, RViz (``ros2 launch rumpl_ros demo.launch.py``).

Arguments:
  bag       the bag to play (default: the package's resource/bags/demo.mcap)
  rviz      start RViz with rviz/rumpl.rviz (default true)
  log_level lifter_node's log level
The node runs with config/demo.yaml (intrinsics from camera_info, extrinsics from /tf_static,
both published by ``rumpl play``).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("rumpl_ros")
    rumpl = os.path.join(get_package_prefix("rumpl_ros"), "lib", "rumpl_ros", "rumpl")
    args = [
        DeclareLaunchArgument("bag", default_value=os.path.join(share, "resource", "bags", "demo.mcap"),
                              description="bag to play in a loop"),
        DeclareLaunchArgument("rviz", default_value="true", description="start RViz (rviz/rumpl.rviz)"),
        DeclareLaunchArgument("log_level", default_value="info", description="lifter_node's log level"),
    ]
    play = ExecuteProcess(cmd=[rumpl, "play", LaunchConfiguration("bag"), "--loop"], output="screen")
    lifter = Node(
        package="rumpl_ros",
        executable="lifter_node",
        name="lifter_node",
        parameters=[os.path.join(share, "config", "demo.yaml")],
        arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
        output="screen",
        emulate_tty=True,
    )
    rviz = Node(
        package="rviz2",
        executable="rviz2",
        name="rviz2",
        arguments=["-d", os.path.join(share, "rviz", "rumpl.rviz")],
        condition=IfCondition(LaunchConfiguration("rviz")),
        output="log",
    )
    return LaunchDescription([*args, lifter, play, rviz])
