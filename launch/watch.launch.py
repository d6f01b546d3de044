"""Watch a trained controller drive: the sim in realtime mode and the policy node.

    ros2 launch led_ros watch.launch.py controller:=runs/exploration-ed-seed1/best.npz
        [task:=exploration] [trial_seed:=0] [trial_index:=0] [mode:=realtime]

The sim runs the controller's task (give task:=positioning for a positioning controller); RViz or
Foxglove shows odom, ir and markers.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    def arg(name: str) -> LaunchConfiguration:
        return LaunchConfiguration(name)

    return LaunchDescription([
        DeclareLaunchArgument("controller", description="a controller .npz written by led-ros train"),
        DeclareLaunchArgument("task", default_value="exploration", description="the controller's task"),
        DeclareLaunchArgument("trial_seed", default_value="0", description="the trial set (S,)"),
        DeclareLaunchArgument("trial_index", default_value="0", description="the trial of that set"),
        DeclareLaunchArgument("mode", default_value="realtime", description="realtime (20 Hz) or lockstep"),
        Node(package="led_ros", executable="sim", name="sim", output="screen",
             parameters=[{"task": arg("task"), "mode": arg("mode"),
                          "trial_seed": ParameterValue(arg("trial_seed"), value_type=int),
                          "trial_index": ParameterValue(arg("trial_index"), value_type=int)}]),
        Node(package="led_ros", executable="policy", name="policy", output="screen",
             parameters=[{"controller": arg("controller")}]),
    ])
