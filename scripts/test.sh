#!/usr/bin/env bash
# The test suite (extra arguments go to pytest), run from the project's root.
LED_ROS_EXTRAS="ros,test"
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
exec python -m pytest "$@"
