#!/usr/bin/env bash
# The main job: train E&D on the exploration task with the default config, writing
# runs/exploration-ed-seed1/, with the node graph up.  The learner node runs the training of
# `led-ros train` (same results, bit for bit) and starts the sim and demonstrator nodes in its own
# process; its parameters are config/learner.yaml's.  Extra arguments: the flags of `led-ros train`
# (--task, --condition, --seed, --iterations, --threads, --config, --out) become the learner's
# parameters, and everything after --ros-args goes to ROS as it is (e.g. --ros-args -p show_every:=50).
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
params=()
ros=()
while [ $# -gt 0 ]; do
    case "$1" in
        --ros-args) shift; ros=("$@"); break ;;
        --task|--condition|--seed|--iterations|--threads|--config|--out)
            [ $# -ge 2 ] || { echo "train.sh: $1 needs a value" >&2; exit 2; }
            params+=(-p "${1#--}:=$2"); shift 2 ;;
        --task=*|--condition=*|--seed=*|--iterations=*|--threads=*|--config=*|--out=*)
            name="${1%%=*}"; params+=(-p "${name#--}:=${1#*=}"); shift ;;
        -h|--help) exec learner --help ;;
        *) echo "train.sh: unknown argument $1 (use led-ros train's --task, --condition, --seed, --iterations," \
                "--threads, --config, --out, or --ros-args ...)" >&2; exit 2 ;;
    esac
done
exec learner --ros-args --params-file config/learner.yaml -p exit_when_done:=true \
    ${params[@]+"${params[@]}"} ${ros[@]+"${ros[@]}"}
