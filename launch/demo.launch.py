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
from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration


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
    lifter = IncludeLaunchDescription(  # lifter.launch.py with the demo bag's parameters
        PythonLaunchDescriptionSource(os.path.join(share, "launch", "lifter.launch.py")),
        launch_arguments={"params_file": os.path.join(share, "config", "demo.yaml"),
                          "rviz": LaunchConfiguration("rviz"), "log_level": LaunchConfiguration("log_level")}.items(),
    )
    return LaunchDescription([*args, lifter, play])
