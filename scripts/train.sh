#!/usr/bin/env bash
# The main job: train E&D on the exploration task with the default config (extra arguments go to
# `led-ros train`), writing runs/exploration-ed-seed1/.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec led-ros train --task exploration --condition ed --seed 1 --config config/exploration.yaml "$@"
