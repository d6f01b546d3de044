# ROS parameters of the learner node (msg_docs/topics.md): the main job of scripts/train.sh, E&D on
# the exploration task with seed 1 and the default config, with the node graph up.
#
#   ros2 run led_ros learner --ros-args --params-file config/learner.yaml [-p seed:=3 ...]
#
# The run directory (out) is runs/<task>-<condition>-seed<N>, as for led-ros train.  Relative paths
# are taken from the working directory (config: also from the package's share directory, where colcon
# and pip install config/).  Leave task, condition, seed, iterations or threads out to take the config
# file's values; -p NAME:=VALUE after the file overrides it.
learner:
  ros__parameters:
    task: exploration
    condition: ed
    seed: 1
    config: config/exploration.yaml
    use_external_sim: false   # true: drive the sim already on the graph
    show_every: 50            # a visible episode of the best network every 50 iterations (each costs ~1 s)
    backend: fast             # graph: every fitness evaluation through the sim (slow)
    sim_timeout: 10.0         # s
    exit_when_done: true      # false: keep the graph up after the training, until Ctrl-C
