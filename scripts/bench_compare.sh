#!/usr/bin/env bash
# The fast engines of git revision REV against this checkout's, side by side in one run, as ratios
# (median and range of interleaved repeats; see led_ros/bench.py, compare_bench).
#
#   bash scripts/bench_compare.sh REV [--seconds S] [--repeats N] [--json]
#
# Python is $LED_ROS_VENV/bin/python (default: the checkout's .venv), with this checkout first on
# PYTHONPATH.  Exit status: 0 done, 2 bad input (not a revision, not a git checkout).
set -euo pipefail
if [ $# -lt 1 ] || [ "${1#-}" != "$1" ]; then
    echo "usage: bench_compare.sh REV [--seconds S] [--repeats N] [--json]" >&2
    exit 2
fi
rev=$1
shift
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
python=${LED_ROS_VENV:-$here/.venv}/bin/python
[ -x "$python" ] || python=python3
PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}" exec "$python" -m led_ros.bench --compare "$rev" "$@"
