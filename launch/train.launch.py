"""Train with the node graph up: the learner, which runs sim and demonstrator in its own process.

    ros2 launch led_ros train.launch.py [config:=config/positioning.yaml] [condition:=ed] [seed:=1]
        [iterations:=-1] [show_every:=50] [backend:=fast] [out:=runs/...]

The arguments are the learner's parameters (msg_docs/topics.md); '' and -1 take the config file's.
The learner exits 0 when the training is done, and 0 when Ctrl-C cuts it short (its checkpoint
resumes; interrupt_status:=130 gives led-ros train's 130, as scripts/train.sh sets).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

# name: (default, type, description); the learner's parameters of the same names.
ARGUMENTS = {
    "config": ("config/exploration.yaml", str, "YAML file of RunConfig keys, or a shipped config's name"),
    "task": ("", str, "exploration, positioning or avoidance; '' = the config file's"),
    "condition": ("", str, "e, d-offline, d-online, ed or d-then-e; '' = the config file's"),
    "seed": ("-1", int, "the run's seed; -1 = the config file's"),
    "iterations": ("-1", int, "training iterations; -1 = the config file's"),
    "out": ("", str, "run directory; '' = runs/<task>-<condition>-seed<N>"),
    "show_every": ("50", int, "a visible episode of the best network every N iterations; 0 = none"),
    "backend": ("fast", str, "fast, or graph (every episode through the sim)"),
    "teacher": ("teaching_input", str, "the topic of teaching inputs that backend graph learns from"),
    "exit_when_done": ("true", bool, "exit once the training is done"),
}


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, _type, text) in ARGUMENTS.items()),
        # No name=: launch_ros would pass `-r __node:=learner`, which renames every node of the
        # process, the in-process sim and demonstrator too.  The node is called learner anyway.
        Node(package="led_ros", executable="learner", output="screen",
             parameters=[{name: ParameterValue(LaunchConfiguration(name), value_type=kind)
                          for name, (_default, kind, _text) in ARGUMENTS.items()}]),
    ])
