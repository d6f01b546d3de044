#!/usr/bin/env bash
# Mutation testing of the ROS-free core with mutmut (configured in setup.cfg [mutmut]).
#   bash scripts/mutate.sh led_ros.core.conditions      # one module's mutants
#   bash scripts/mutate.sh                              # every configured module (about an hour)
# Then `mutmut results` lists the survivors and `mutmut show NAME` prints one as a diff.
# mutmut works in ./mutants (git-ignored), a copy of the tree with every mutant built in.
LED_ROS_EXTRAS="ros,test,dev"
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
if [ $# -gt 0 ]; then
    exec mutmut run "$1*"
fi
exec mutmut run
