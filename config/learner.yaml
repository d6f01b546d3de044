# ROS parameters of the learner node (msg_docs/topics.md): the main job of scripts/train.sh, E&D on
# the exploration task with seed 1 and the default config, with the node graph up.
#
#   ros2 run led_ros learner --ros-args --params-file config/learner.yaml [-p seed:=3 ...]
#
# The task, condition and seed are the config file's (config/exploration.yaml: exploration, and
# RunConfig's defaults ed and 1); -p task:=, condition:=, seed:=, iterations:= or threads:= after
# this file override them.  The run directory (out) is runs/<task>-<condition>-seed<N>, as for
# led-ros train.  Relative paths are taken from the working directory (config: also from the
# package's share directory, where colcon and pip install config/).
learner:
  ros__parameters:
    config: config/exploration.yaml
    use_external_sim: false   # true: drive the sim already on the graph
    show_every: 50            # a visible episode of the best network every 50 iterations (each costs ~1 s)
    backend: fast             # graph: every fitness and learning episode through the sim (slow)
    teacher: teaching_input   # the topic backend graph learns from (the demonstrator node's)
    sim_timeout: 10.0         # s
    exit_when_done: true      # false: keep the graph up after the training, until Ctrl-C
