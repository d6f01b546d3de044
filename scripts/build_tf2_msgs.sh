#!/usr/bin/env bash
# Builds interfaces/tf2_msgs into the venv VENV (the one argument), as colcon would build it in a
# ROS workspace: the ROS 2 Jazzy wheels have no tf2_msgs, the type of the sim's /tf, but they have
# ament_cmake and the rosidl generators (setup.py's ros extra).  scripts/env.sh runs it once per
# venv and again only when interfaces/tf2_msgs, this script or the packaging changes.
# Exit 0 when built; 3, after one line on stderr, when this machine lacks a build tool (the sim then
# publishes no TF); 1 when the build itself fails, with the end of its log.
set -euo pipefail
venv="$(cd "$1" && pwd)"
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/../interfaces/tf2_msgs" && pwd)"

missing=""
for tool in cmake cc c++; do command -v "$tool" >/dev/null || missing="$missing $tool"; done
# The generated Python bindings are a C extension.
"$venv/bin/python" -c 'import os, sys, sysconfig; sys.exit(not os.path.isfile(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
    || missing="$missing Python.h"
if [ -n "$missing" ]; then
    echo "led_ros: no /tf from the sim: building tf2_msgs needs${missing} (Debian/Ubuntu: apt-get install cmake g++ python3.11-dev; then bash $0 $venv)" >&2
    exit 3
fi

echo "led_ros: building tf2_msgs into $venv (once; about half a minute) ..." >&2
build="$(mktemp -d)"
trap 'rm -rf "$build"' EXIT
log="$build/build.log"
if ! { PATH="$venv/bin:$PATH" cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
           -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$venv/bin/python" \
       && cmake --build "$build" -j "$(nproc)" && cmake --install "$build"; } >"$log" 2>&1; then
    tail -n 30 "$log" >&2
    echo "led_ros: building tf2_msgs into $venv failed (the lines above end its log)" >&2
    exit 1
fi
