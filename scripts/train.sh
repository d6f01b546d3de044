#!/usr/bin/env bash
# The main job: `ros2 run led_ros learner` with config/learner.yaml's parameters, which train E&D on
# the exploration task (config/exploration.yaml, seed 1) into runs/exploration-ed-seed1/ with the
# node graph up.  The learner runs the training of `led-ros train` (same results, bit for bit) and
# starts the sim and demonstrator nodes in its own process.
#
#   bash scripts/train.sh [--config FILE] [--task T] [--condition C] [--seed N] [--iterations N]
#                         [--threads N] [--out DIR] [--force] [--ros-args ...]
#
# The flags are those of `led-ros train`: the config file's task, condition and seed hold unless a
# flag names another; --force trains into a directory that holds another run (or none), replacing
# only led_ros's own files there.  Relative paths are the caller's; --config positioning is the
# shipped config whatever the working directory holds, and a relative path naming nothing there is
# looked for among the shipped files (--config config/positioning.yaml from anywhere).  Everything
# after --ros-args goes to ROS as it is (e.g. --ros-args -p show_every:=50).  Exit status: 0 done,
# 130 interrupted (the checkpoint resumes; the learner's interrupt_status, which is 0 for a plain
# `ros2 run led_ros learner`), 2 bad input.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
params=()
ros=()
# ROS reads a -p value as YAML (--out 2024 would be an int, "a: b" a mapping): the string
# parameters go as single-quoted YAML strings, a quote inside doubled.
param() {
    case "$1" in
        task|condition|config|out) local quote="'"; params+=(-p "$1:='${2//$quote/$quote$quote}'") ;;
        *) params+=(-p "$1:=$2") ;;
    esac
}
while [ $# -gt 0 ]; do
    case "$1" in
        --ros-args) shift; ros=("$@"); break ;;
        --force) params+=(-p "force:=true"); shift ;;
        --task|--condition|--seed|--iterations|--threads|--config|--out)
            [ $# -ge 2 ] || { echo "train.sh: $1 needs a value" >&2; exit 2; }
            param "${1#--}" "$2"; shift 2 ;;
        --task=*|--condition=*|--seed=*|--iterations=*|--threads=*|--config=*|--out=*)
            name="${1%%=*}"; param "${name#--}" "${1#*=}"; shift ;;
        -h|--help) exec "$VENV/lib/led_ros/learner" --help ;;
        *) echo "train.sh: unknown argument $1 (use led-ros train's --task, --condition, --seed, --iterations," \
                "--threads, --config, --out, --force, or --ros-args ...)" >&2; exit 2 ;;
    esac
done
exec "$VENV/lib/led_ros/learner" --ros-args --params-file "$ROOT/config/learner.yaml" -p exit_when_done:=true \
    -p interrupt_status:=130 \
    ${params[@]+"${params[@]}"} ${ros[@]+"${ros[@]}"}
