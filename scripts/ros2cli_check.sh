#!/usr/bin/env bash
# The node graph against the real ROS 2 Jazzy command line: ros2cli, rosidl_runtime_py, launch and
# launch_ros built from their sources into a throwaway venv, then the checks of issue 29, one table row
# each (| check | OK/FAIL/SKIP | detail |).  Not part of CI: it needs the sources (docs/ros.md).
#
#   bash scripts/ros2cli_check.sh [--domain N] ROS2CLI ROSIDL_RUNTIME_PY LAUNCH LAUNCH_ROS
#
# Each argument is a jazzy checkout of that repository.  The ROS domain is --domain N, else
# LED_ROS_DOMAIN_ID, else the first of the test suite's ids (test/domains.py) that no other graph
# holds; the script holds it by the suite's lock file while it runs.  Exit status: 0 every row OK or
# SKIP, 1 a row FAIL, 2 bad arguments.
set -euo pipefail

USAGE="usage: bash scripts/ros2cli_check.sh [--domain N] ROS2CLI ROSIDL_RUNTIME_PY LAUNCH LAUNCH_ROS"
die() { echo "ros2cli_check: $*" >&2; exit 2; }

sources=()
while [ $# -gt 0 ]; do
    case "$1" in
        --domain) [ $# -ge 2 ] || die "--domain needs a value ($USAGE)"; export LED_ROS_DOMAIN_ID="$2"; shift 2 ;;
        --domain=*) export LED_ROS_DOMAIN_ID="${1#*=}"; shift ;;
        -h|--help) echo "$USAGE"; exit 0 ;;
        -*) die "unknown option ${1:0:80} ($USAGE)" ;;
        *) sources+=("$1"); shift ;;
    esac
done
[ ${#sources[@]} -eq 4 ] || die "needs the four source folders, got ${#sources[@]} ($USAGE)"
# each repository's name, then a file that only its checkout has
expected=(ros2cli/ros2cli/setup.py rosidl_runtime_py/setup.py launch/launch/setup.py launch_ros/launch_ros/setup.py)
for i in 0 1 2 3; do
    marker="${expected[$i]#*/}"
    [ -f "${sources[$i]}/$marker" ] || die "$(printf %q "${sources[$i]:0:80}") is not a ${expected[$i]%%/*} checkout (no $marker)"
    sources[i]="$(cd "${sources[$i]}" && pwd)"
done
ROS2CLI_SRC="${sources[0]}" RUNTIME_SRC="${sources[1]}" LAUNCH_SRC="${sources[2]}" LAUNCH_ROS_SRC="${sources[3]}"

WORK="$(mktemp -d "${TMPDIR:-/tmp}/led_ros-ros2cli.XXXXXX")"
declare -A GROUP=()  # name -> process group (= session) id of a background command
cleanup() {
    local pg
    for pg in "${GROUP[@]}"; do kill -KILL -- "-$pg" 2>/dev/null || true; done
    if command -v ros2 >/dev/null && [ "$(command -v ros2)" = "$WORK/venv/bin/ros2" ]; then
        timeout 10 ros2 daemon stop >/dev/null 2>&1 || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# The domain, held by test/domains.py's lock file so that a test suite started meanwhile avoids it.
LOCKS="${TMPDIR:-/tmp}/led_ros-test-domains"
mkdir -p "$LOCKS"
hold_domain() {
    exec {DOMAIN_LOCK}>"$LOCKS/$1.lock"
    flock -n "$DOMAIN_LOCK" || { exec {DOMAIN_LOCK}>&-; unset DOMAIN_LOCK; return 1; }
}
if [ -z "${LED_ROS_DOMAIN_ID:-}" ]; then
    for id in $(seq 1 101); do
        [ "$id" != 42 ] && hold_domain "$id" && { export LED_ROS_DOMAIN_ID="$id"; break; }
    done
    [ -n "${LED_ROS_DOMAIN_ID:-}" ] || die "every ROS domain id of test/domains.py's range is held"
fi

export LED_ROS_VENV="$WORK/venv" LED_ROS_EXTRAS=ros
# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"  # checks the domain id, builds the venv, sets the ament prefix
[ -n "${DOMAIN_LOCK:-}" ] || hold_domain "$ROS_DOMAIN_ID" || die "ROS domain $ROS_DOMAIN_ID is held by another led_ros graph"
export PYTHONUNBUFFERED=1 ROS_LOG_DIR="$WORK/ros_log"  # unbuffered: each line as it happens
cd "$WORK"  # the learner's run and the recordings land here

echo "ros2cli_check: building ros2cli, rosidl_runtime_py, launch and launch_ros into $VENV ..." >&2
# Their PyPI dependencies that the ROS 2 wheels lack, then the packages themselves, without the
# dependencies pip would look for on PyPI under their ROS names.
python -m pip install --quiet psutil osrf-pycommon
python -m pip install --quiet --no-deps \
    "$ROS2CLI_SRC"/{ros2cli,ros2pkg,ros2run,ros2node,ros2topic,ros2param,ros2service} \
    "$RUNTIME_SRC" "$LAUNCH_SRC/launch" "$LAUNCH_ROS_SRC"/{launch_ros,ros2launch} > "$WORK/build.log" 2>&1 ||
    { tail -n 30 "$WORK/build.log" >&2; echo "ros2cli_check: the sources did not build" >&2; exit 1; }
# launch_ros imports composition_interfaces for composable nodes, which led_ros does not use, and
# the wheels do not have it: a stub with the three services' names.
stub="$(python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/composition_interfaces"
mkdir -p "$stub"
: > "$stub/__init__.py"
cat > "$stub/srv.py" <<'EOF'
"""Stub (scripts/ros2cli_check.sh): the names launch_ros imports; led_ros loads no composable node."""


class _Service:
    class Request:
        pass

    class Response:
        pass


class LoadNode(_Service):
    pass


class UnloadNode(_Service):
    pass


class ListNodes(_Service):
    pass
EOF

# --- helpers --------------------------------------------------------------------------------------

failures=0
TABLE="$WORK/table.md"
printf '| check | result | detail |\n|---|---|---|\n' > "$TABLE"
row() {  # row CHECK OK|FAIL|SKIP DETAIL
    printf '| %s | %s | %s |\n' "$1" "$2" "$3" | tee -a "$TABLE" >&2
    [ "$2" != FAIL ] || failures=$((failures + 1))
}
cli() { timeout 30 ros2 "$@" 2>&1; }  # a ros2 command that must answer, output and errors together
# says PATTERN ARGS...: `ros2 ARGS` prints PATTERN.  Never `cli | grep -q`: grep's early exit makes
# ros2 fail on a closed pipe, and pipefail then fails the match.
says() {
    local pattern="$1" out
    shift
    out="$(cli "$@")" || true
    grep -qE -- "$pattern" <<< "$out"
}

start() {  # start NAME COMMAND...: in a session of its own (as a terminal runs it), output in NAME.log
    local name="$1"
    shift
    setsid "$@" > "$WORK/$name.log" 2>&1 < /dev/null &
    GROUP[$name]=$!
}
# alive NAME: a process of NAME's session runs (not the zombie of a leader not yet waited for)
alive() { ps -s "${GROUP[$1]}" -o stat= | awk '!/^Z/ { n++ } END { exit !n }'; }
STATUS=""  # stop's result: the exit status of NAME's first process, "killed" if it had to be
stop() {  # stop NAME [SIGNAL] [SECONDS]: signal the group as Ctrl-C does, wait for every process
    local name="$1" signal="${2:-INT}" seconds="${3:-5}" end
    kill -s "$signal" -- "-${GROUP[$name]}" 2>/dev/null || true
    end=$(( $(date +%s%N) + seconds * 1000000000 ))
    while alive "$name" && [ "$(date +%s%N)" -lt "$end" ]; do sleep 0.05; done
    if alive "$name"; then
        kill -KILL -- "-${GROUP[$name]}" 2>/dev/null || true
        wait "${GROUP[$name]}" || true
        STATUS=killed
    else
        STATUS=0
        wait "${GROUP[$name]}" || STATUS=$?
    fi
    unset "GROUP[$name]"
}
ended() {  # ended NAME SECONDS: wait for NAME to exit by itself; STATUS as stop's
    local name="$1" end=$(( $(date +%s) + $2 ))
    while alive "$name" && [ "$(date +%s)" -lt "$end" ]; do sleep 0.2; done
    if alive "$name"; then stop "$name" KILL 1; else stop "$name" INT 0; fi
}
wait_for_log() {  # wait_for_log NAME PATTERN SECONDS
    local end=$(( $(date +%s) + $3 ))
    until grep -qs -- "$2" "$WORK/$1.log"; do  # -s: the background child may not have made the log yet
        [ "$(date +%s)" -lt "$end" ] && alive "$1" || return 1
        sleep 0.5
    done
}
listed() {  # listed NODE...: every NODE is in ros2 node list
    local list node
    list="$(cli node list)" || return 1
    for node in "$@"; do grep -qx -- "$node" <<< "$list" || return 1; done
}
wait_for_nodes() {  # wait_for_nodes SECONDS NODE...
    local end=$(( $(date +%s) + $1 ))
    shift
    until listed "$@"; do [ "$(date +%s)" -lt "$end" ] || return 1; sleep 0.5; done
}
clean_exit() {  # clean_exit NAME: the stop left status 0, and the log no error and no stalled teardown
    [ "$STATUS" = 0 ] && ! grep -qE 'Traceback|\[ERROR\]|process has died|Timeout \(0:' "$WORK/$1.log"
}
tail_log() { echo "--- last lines of $1.log:" >&2; tail -n "${2:-15}" "$WORK/$1.log" >&2; }
field() { sed -n "s/^ *$1: *//p" | head -n 1; }  # field NAME < YAML: the first value of NAME

# --- checks ---------------------------------------------------------------------------------------

check_pkg_executables() {
    local out missing="" exe
    out="$(cli pkg executables led_ros)" || true
    for exe in sim demonstrator policy learner record replay; do
        grep -qx "led_ros $exe" <<< "$out" || missing="$missing $exe"
    done
    if [ -z "$missing" ]; then row "ros2 pkg executables led_ros" OK "$(grep -c '^led_ros ' <<< "$out") executables: the six nodes and led-ros"
    else row "ros2 pkg executables led_ros" FAIL "missing:$missing"; fi
}

check_node_info() {  # check_node_info NODE...: each lists its publishers and services
    local node out bad=""
    for node in "$@"; do
        out="$(cli node info "$node")" || true
        grep -q "Publishers:" <<< "$out" && grep -q "Service Servers:" <<< "$out" || bad="$bad $node"
    done
    if [ -z "$bad" ]; then row "ros2 node info $*" OK "publishers, subscribers, services listed"
    else row "ros2 node info $*" FAIL "no info for$bad"; fi
}

check_params() {  # check_params NODE NAME: dump all, get and describe NAME
    local node="$1" name="$2" dump value describe
    wait_for_nodes 30 "$node" || true  # get and describe ask the daemon, which may not know it yet
    dump="$(cli param dump "$node")" || true
    value="$(cli param get "$node" "$name")" || true
    describe="$(cli param describe "$node" "$name")" || true
    if grep -q "ros__parameters:" <<< "$dump" && grep -q "value is" <<< "$value" \
            && grep -q "Description:" <<< "$describe" && ! grep -q "Description: *$" <<< "$describe"; then
        row "ros2 param dump/get/describe $node" OK "$(grep -c '^    [a-z_]*:' <<< "$dump") parameters; $name: $(sed -n 's/.*value is: //p' <<< "$value")$(grep -o 'Read only: true' <<< "$describe" | sed 's/^/, /')"
    else
        row "ros2 param dump/get/describe $node" FAIL "dump, get or describe of $name failed: $(tr '\n' ' ' <<< "$value$describe" | cut -c1-120)"
    fi
}

check_progress_topics() {  # the learner's progress, echoed by name with the type given
    local f out echoed=0 first="" latest bad=""
    for f in iteration best mean special demo_mse eval_steps demo_steps; do
        out="$(cli topic echo --once "/training/$f" std_msgs/msg/Float64)" || true
        if grep -q "^data:" <<< "$out"; then echoed=$((echoed + 1)); else bad="$bad $f"; fi
        # --once prints the oldest message of the kept history (transient-local, keep-last 1000)
        case "$f" in iteration|best) first="$first $f $(field data <<< "$out")," ;; esac
    done
    out="$(cli topic echo --once /training/progress std_msgs/msg/Float64MultiArray)" || true
    grep -q "label: iteration best mean" <<< "$out" || bad="$bad progress"
    latest="$(sed -n '/^data:/{n;s/^- //p;}' <<< "$out")"  # the row's first element: its iteration
    out="$(cli topic echo --once /training/status diagnostic_msgs/msg/DiagnosticArray)" || true
    grep -q "value: done" <<< "$out" || bad="$bad status"
    if [ -z "$bad" ]; then row "echo /training/<field>, progress, status" OK "$echoed of 7 fields (--once: the first kept,${first%,}); progress: labelled, iteration $latest; status: done"
    else row "echo /training/<field>, progress, status" FAIL "not echoed:$bad"; fi
}

check_launch_stop() {  # check_launch_stop NAME FILE: Ctrl-C to a launch, status 0, no error reported
    local started
    started=$(date +%s%N)
    stop "$1"
    if clean_exit "$1"; then
        row "ros2 launch led_ros $2" OK "ran; Ctrl-C: status 0 in $(( ($(date +%s%N) - started) / 1000000 )) ms, no error"
    else
        row "ros2 launch led_ros $2" FAIL "Ctrl-C: status $STATUS, or an error or a stalled teardown's stacks in the log"
        tail_log "$1"
    fi
}

check_train_launch() {  # train.launch.py: progress by name, the learner's node and parameters
    start train ros2 launch led_ros train.launch.py iterations:=2 show_every:=1 exit_when_done:=false \
        out:="$WORK/run"
    # a first run compiles the numba kernels: minutes on a loaded machine
    if ! wait_for_log train "training done" 900; then
        row "ros2 launch led_ros train.launch.py" FAIL "no 'training done' in 15 min"
        tail_log train
        stop train
        return
    fi
    check_progress_topics
    check_node_info /learner
    check_params /learner iterations
    check_launch_stop train train.launch.py
}

check_hz() {  # realtime mode: /ir at the sim's 20 Hz
    local out rate
    out="$(timeout -s INT 12 ros2 topic hz /ir --window 100 2>&1)" || true
    rate="$(sed -n 's/^average rate: //p' <<< "$out" | tail -n 1)"
    if [ -n "$rate" ] && awk -v r="$rate" 'BEGIN { exit !(r > 19 && r < 21) }'; then
        row "ros2 topic hz /ir (realtime)" OK "$rate Hz"
    else
        row "ros2 topic hz /ir (realtime)" FAIL "average rate '${rate:-none}', 19 to 21 expected"
    fi
}

check_echo_every_topic() {  # echo --once on every topic the graph has, but the two of rclpy's own
    local topics topic out ok="" bad=""
    topics="$(cli topic list | grep -vxE '/rosout|/parameter_events|/episode/result|/tf|/tf_static')" || true
    for topic in $topics; do
        out="$(cli topic echo --once "$topic")" || true
        if [ -n "$out" ] && ! grep -qE "Could not|Traceback|error" <<< "$out"; then ok="$ok $topic"; else bad="$bad $topic"; fi
    done
    if [ -n "$ok" ] && [ -z "$bad" ]; then row "ros2 topic echo --once, every topic" OK "${ok# }"
    else row "ros2 topic echo --once, every topic" FAIL "nothing from:${bad:- any topic}"; fi
}

service_ok() { says "success=True" service call "$1" std_srvs/srv/Trigger; }

check_result_and_services() {  # the sim's services, and the result they make readable on echo
    local out bad=""
    start result ros2 topic echo --once /episode/result diagnostic_msgs/msg/DiagnosticArray
    sleep 3  # the echo's discovery
    service_ok /episode_status || bad="$bad episode_status"
    service_ok /end_episode || bad="$bad end_episode"
    ended result 10
    out="$(cat "$WORK/result.log")"
    if grep -q "key: fitness" <<< "$out"; then
        row "ros2 topic echo /episode/result" OK "$(grep -A1 'key: fitness' <<< "$out" | field value | sed 's/^/fitness /'), $(grep -A1 'key: reason' <<< "$out" | field value)"
    else
        row "ros2 topic echo /episode/result" FAIL "no DiagnosticArray with the result"
    fi
    service_ok /reset || bad="$bad reset"
    if [ -z "$bad" ]; then row "ros2 service call (sim)" OK "episode_status, end_episode, reset: success=True"
    else row "ros2 service call (sim)" FAIL "failed:$bad"; fi
}

check_tf() {  # TF; tf2_msgs is env.sh's build (scripts/build_tf2_msgs.sh), which a machine without cmake skips
    local out
    if ! python -c "import tf2_msgs.msg" 2>/dev/null; then
        row "ros2 topic echo /tf --once" SKIP "tf2_msgs is not importable in the venv (env.sh could not build it)"
        return
    fi
    out="$(cli topic echo --once /tf tf2_msgs/msg/TFMessage)" || true
    if grep -q "child_frame_id: base_link" <<< "$out"; then row "ros2 topic echo /tf --once" OK "odom -> base_link"
    else row "ros2 topic echo /tf --once" FAIL "no odom -> base_link transform"; fi
}

check_watch_launch() {  # watch.launch.py (realtime sim, policy) and a demonstrator for teaching_input
    if [ ! -f "$WORK/run/best.npz" ]; then
        row "ros2 launch led_ros watch.launch.py" SKIP "no controller: the training failed"
        return
    fi
    start watch ros2 launch led_ros watch.launch.py controller:="$WORK/run/best.npz"
    start teacher ros2 run led_ros demonstrator
    if ! wait_for_nodes 60 /sim /policy /demonstrator; then
        row "ros2 launch led_ros watch.launch.py" FAIL "/sim, /policy or /demonstrator not listed in 60 s"
        tail_log watch
        stop watch; stop teacher
        return
    fi
    check_hz
    check_echo_every_topic
    check_tf
    check_result_and_services
    check_node_info /sim /policy /demonstrator
    check_params /sim trial_index
    check_params /policy controller
    check_params /demonstrator drive
    stop teacher
    check_launch_stop watch watch.launch.py
}

arrivals() {  # arrivals NAME TOPIC TYPE FIELD: in the background, each value with its arrival time
    # shellcheck disable=SC2016  # the inner shell's arguments and $EPOCHREALTIME
    start "$1" bash -c 'ros2 topic echo "$1" "$2" --field "$3" |
        while IFS= read -r line; do echo "$EPOCHREALTIME $line"; done' arrivals "$2" "$3" "$4"
}

check_cmd_vel_timeout() {  # realtime: the wheels stop cmd_vel_timeout s after the last command
    local last stop_at
    start tsim ros2 run led_ros sim --ros-args -p mode:=realtime
    wait_for_nodes 60 /sim || true
    arrivals cmds /cmd_vel geometry_msgs/msg/Twist linear.x
    arrivals odoms /odom nav_msgs/msg/Odometry twist.twist.linear.x
    sleep 4  # both echoes discovered
    # -w 2: publish once both the sim and the echo have matched, or the first commands reach neither
    cli topic pub -w 2 --times 10 -r 10 /cmd_vel geometry_msgs/msg/Twist "{linear: {x: 0.05}}" > /dev/null || true
    sleep 2
    stop cmds; stop odoms; stop tsim
    last="$(awk '$2 == "0.05" { t = $1 } END { print t }' "$WORK/cmds.log")"
    stop_at="$(awk -v t="${last:-0}" '$1 > t && $2 == "0.0" { print $1; exit }' "$WORK/odoms.log")"
    if [ -n "$last" ] && [ -n "$stop_at" ] && grep -q ' 0.05' "$WORK/odoms.log"; then
        local delay
        delay="$(awk -v a="$last" -v b="$stop_at" 'BEGIN { printf "%.2f", b - a }')"
        if awk -v d="$delay" 'BEGIN { exit !(d > 0.45 && d < 0.75) }'; then
            row "cmd_vel timeout (realtime)" OK "the robot stops ${delay} s after the last command"
        else
            row "cmd_vel timeout (realtime)" FAIL "the robot stops ${delay} s after the last command, 0.5 to 0.6 expected"
        fi
    else
        row "cmd_vel timeout (realtime)" FAIL "no command seen, or the robot never moved or stopped"
    fi
}

check_positioning_scans() {  # the camera scans, which only the positioning task publishes
    local topic bad=""
    start psim ros2 run led_ros sim --ros-args -p task:=positioning -p mode:=realtime
    wait_for_nodes 60 /sim || true
    for topic in /camera/red /camera/blue; do
        says "intensities:" topic echo --once "$topic" sensor_msgs/msg/LaserScan || bad="$bad $topic"
    done
    stop psim
    if [ -z "$bad" ]; then row "ros2 topic echo --once, positioning's scans" OK "/camera/red /camera/blue"
    else row "ros2 topic echo --once, positioning's scans" FAIL "nothing from$bad"; fi
}

episode_over() { says "reason.: .(truncated|ended)" service call /episode_status std_srvs/srv/Trigger; }

check_record() {  # demonstrate.launch.py, recorded by the record node for one whole episode
    local end
    start demo ros2 launch led_ros demonstrate.launch.py
    wait_for_nodes 60 /sim /demonstrator || true
    end=$(( $(date +%s) + 60 ))
    until episode_over || [ "$(date +%s)" -gt "$end" ]; do sleep 1; done  # the autostarted one
    start rec ros2 run led_ros record "$WORK/bag" --episodes 1
    wait_for_log rec "first message on /markers" 60 || true
    sleep 2  # the streams' subscriptions
    check_params /record episodes
    service_ok /reset || true
    ended rec 120
    if [ "$STATUS" = 0 ] && [ -f "$WORK/bag/metadata.yaml" ]; then
        row "ros2 run led_ros record (one episode)" OK "$(grep -o 'recorded .*' "$WORK/rec.log" | head -n 1)"
    else
        row "ros2 run led_ros record (one episode)" FAIL "status $STATUS, no bag"
        tail_log rec
    fi
    check_launch_stop demo demonstrate.launch.py
}

bag_counts() {  # bag_counts BAG: "topic count reliability durability" per topic
    python -c 'import sys
from led_ros.bags.reader import open_bag
for t in sorted(open_bag(sys.argv[1]).topics.values(), key=lambda t: t.name):
    print(t.name, t.count, t.qos[0].reliability if t.qos else "-", t.qos[0].durability if t.qos else "-")' "$1"
}

check_replay() {  # record -> replay -> record: the same messages and QoS; the replay's services
    local topics bad="" end
    [ -f "$WORK/bag/metadata.yaml" ] || { row "record -> replay -> record" SKIP "no recording"; return; }
    topics="$(bag_counts "$WORK/bag" | wc -l)"
    start rep ros2 run led_ros replay "$WORK/bag" --start-paused
    start rec2 ros2 run led_ros record "$WORK/bag2" --episodes 1
    end=$(( $(date +%s) + 60 ))
    until [ "$(grep -c 'subscriber matched' "$WORK/rep.log")" -ge "$topics" ] || [ "$(date +%s)" -gt "$end" ]; do sleep 0.5; done
    check_params /replay rate
    says successful param set /replay rate 10.0 || bad="$bad param-set-rate"
    service_ok /replay/resume || bad="$bad resume"
    service_ok /replay/pause || bad="$bad pause"
    service_ok /replay/toggle_paused || bad="$bad toggle_paused"
    if [ -z "$bad" ]; then row "ros2 service call (replay)" OK "resume, pause, toggle_paused: success=True; param set rate"
    else row "ros2 service call (replay)" FAIL "failed:$bad"; fi
    ended rep 60
    ended rec2 30
    if [ -f "$WORK/bag2/metadata.yaml" ] && [ "$(bag_counts "$WORK/bag")" = "$(bag_counts "$WORK/bag2")" ]; then
        row "record -> replay -> record" OK "equal counts and QoS: $(bag_counts "$WORK/bag" | awk '{ printf "%s%s %s", s, $1, $2; s = ", " }')"
    else
        row "record -> replay -> record" FAIL "the two recordings differ"
        diff <(bag_counts "$WORK/bag") <(bag_counts "$WORK/bag2" 2>&1) >&2 || true
    fi
}

check_replay_launch() {
    [ -f "$WORK/bag/metadata.yaml" ] || { row "ros2 launch led_ros replay.launch.py" SKIP "no recording"; return; }
    start replay ros2 launch led_ros replay.launch.py bag:="$WORK/bag" loop:=true
    if wait_for_nodes 60 /replay && says "frame_id: odom" topic echo --once /odom; then
        check_launch_stop replay replay.launch.py
    else
        row "ros2 launch led_ros replay.launch.py" FAIL "no /replay, or no /odom from it"
        tail_log replay
        stop replay
    fi
}

check_launch_rounds() {  # ten Ctrl-Cs of a hot demonstrate.launch.py; the graph after each
    local round clean=0 hot=0 slowest=0 leave=0 miscounted="" sent exited took gone
    for round in $(seq 1 10); do
        start round ros2 launch led_ros demonstrate.launch.py
        wait_for_nodes 60 /sim /demonstrator || true
        # each listed once: a node of an earlier round still in the graph would be listed again
        [ "$(cli node list | grep -cxE '/sim|/demonstrator')" = 2 ] || miscounted="$miscounted $round"
        # hot: an episode too long to end before the signal, the demonstrator driving it
        cli param set /sim trial_steps 1000000 > /dev/null || true
        service_ok /reset || true
        if says '"reason": "running"' service call /episode_status std_srvs/srv/Trigger; then hot=$((hot + 1)); fi
        sent=$(date +%s%N)
        stop round
        exited=$(date +%s%N)
        took=$(( (exited - sent) / 1000000 ))
        if clean_exit round; then clean=$((clean + 1)); else tail_log round 5; fi
        [ "$took" -le "$slowest" ] || slowest=$took
        # from the processes' exit, as test/test_shutdown.py measures it; each poll's own time included
        while says '^/(sim|demonstrator)$' node list && [ $(( $(date +%s%N) - exited )) -lt 30000000000 ]; do
            sleep 0.1
        done
        gone=$(( ($(date +%s%N) - exited) / 1000000 ))
        [ "$gone" -le "$leave" ] || leave=$gone
    done
    if [ "$clean" = 10 ] && [ "$hot" = 10 ]; then
        row "10 Ctrl-Cs of a hot launch (demonstrate.launch.py)" OK "10 of 10 running, stopped with status 0, no error; slowest ${slowest} ms"
    else
        row "10 Ctrl-Cs of a hot launch (demonstrate.launch.py)" FAIL "$clean of 10 clean, $hot of 10 running at the signal"
    fi
    if [ -z "$miscounted" ]; then row "ros2 node list, 10 launch rounds" OK "/sim and /demonstrator listed once in every round"
    else row "ros2 node list, 10 launch rounds" FAIL "/sim and /demonstrator not listed once each in rounds$miscounted"; fi
    if [ "$leave" -le 2000 ]; then
        row "nodes leave the graph after Ctrl-C" OK "gone from ros2 node list ${leave} ms after their exit (slowest of 10, the listing's time included)"
    else
        row "nodes leave the graph after Ctrl-C" FAIL "listed until ${leave} ms after their exit (2000 allowed)"
    fi
}

# --- run ------------------------------------------------------------------------------------------

began=$(date +%s)
timeout 30 ros2 daemon start > /dev/null 2>&1 || true  # the CLI's graph cache, as a user's shell has it
check_pkg_executables
check_train_launch
check_watch_launch
check_cmd_vel_timeout
check_positioning_scans
check_record
check_replay
check_replay_launch
check_launch_rounds

echo >&2
cat "$TABLE"
echo "ros2cli_check: $failures FAIL, in $(( $(date +%s) - began )) s after the build (ROS_DOMAIN_ID $ROS_DOMAIN_ID)"
[ "$failures" = 0 ]
