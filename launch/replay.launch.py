"""Replay a recording on its topics, with its /clock, for RViz, Foxglove or nodes with use_sim_time.

    ros2 launch led_ros replay.launch.py bag:=runs/exploration-ed-seed1/bags/best [rate:=1.0] [loop:=false]

rate, loop and paused are the replay node's parameters: `ros2 param set /replay rate 4.0` changes
the speed while it plays.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("bag", description="a bag directory or .mcap file"),
        DeclareLaunchArgument("rate", default_value="1.0", description="speed factor, 0.001 to 1000"),
        DeclareLaunchArgument("loop", default_value="false", description="start again after the last message"),
        Node(package="led_ros", executable="replay", name="replay", output="screen",
             parameters=[{"bag": ParameterValue(LaunchConfiguration("bag"), value_type=str),
                          "rate": ParameterValue(LaunchConfiguration("rate"), value_type=float),
                          "loop": ParameterValue(LaunchConfiguration("loop"), value_type=bool)}]),
    ])
