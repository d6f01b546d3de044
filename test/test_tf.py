"""The sim's TF as RViz uses it: ``/tf`` carries ``odom`` -> ``base_link``, stamped like ``odom``, and
a scan point carried into ``odom`` through it lands on the obstacle the sim's world has there.

The sim runs as its own process (``ros2 run led_ros sim``) on a ROS_DOMAIN_ID of this module's
(test/domains.py); the probe drives it in lockstep and composes the transforms by hand, with the
quaternion maths written out here rather than taken from tf2 (not in the wheels) or led_ros.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the probe's own DDS participant

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

import graph_processes
from domains import domain_id
from led_ros import messages as m
from led_ros.nodes import qos
from led_ros.tasks import get_task

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = domain_id("tf")
WORLD = get_task("exploration").world()
STEPS = 600  # enough to drive into a wall or cylinder and turn there from any start of the trial set
# A scan point is a float32 range (relative error 6e-8: under 5e-9 m at the IR's 0.0675 m reach)
# carried through a float64 transform: 1 um holds it with room to spare, and is far below the
# centimetres a wrong rotation or translation moves the point.
SURFACE_TOLERANCE = 1e-6  # m
# The RIHS01 type hash of Jazzy's tf2_msgs/msg/TFMessage, with which a ROS install's tf2 listeners,
# RViz and ros2 topic echo advertise it: built from the same one-line definition, ours is the same.
JAZZY_TF_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def rotate(q, v: tuple[float, float, float]) -> np.ndarray:
    """v rotated by the unit quaternion q (x, y, z, w): q v q*, written out."""
    u = np.array([q.x, q.y, q.z])
    t = 2.0 * np.cross(u, v)
    return np.asarray(v) + q.w * t + np.cross(u, t)


def to_odom(transform, point: tuple[float, float, float]) -> np.ndarray:
    """A point of the transform's child frame in its parent frame."""
    tr = transform.transform.translation
    return rotate(transform.transform.rotation, point) + (tr.x, tr.y, tr.z)


def stamps(messages: list) -> set[int]:
    """The distinct stamps (ns) of odom or tf messages (a lockstep resend repeats one)."""
    return {m.ns_from_time(msg.transforms[0].header.stamp if hasattr(msg, "transforms") else msg.header.stamp)
            for msg in messages}


def surface_gap(p: np.ndarray, cylinders: np.ndarray) -> float:
    """The distance (m) from a point in odom to the nearest surface of the world: a wall of
    [0, arena_size]^2 or a cylinder's side."""
    walls = (p[0], WORLD.arena_size - p[0], p[1], WORLD.arena_size - p[1])
    sides = [abs(math.hypot(p[0] - cx, p[1] - cy) - WORLD.cylinder_radius) for cx, cy in cylinders]
    return min([abs(w) for w in walls] + sides)


@pytest.fixture
def drive(tmp_path):
    """The sim process and the probe; the probe then runs one lockstep episode (forward until a beam
    returns, then turning on the spot, so the beams sweep the obstacle at changing headings) and
    returns what it received: (reset state, tf messages, odom messages, scans with a return)."""
    tf2_msgs = pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs was not built here (scripts/build_tf2_msgs.sh)")
    sim = graph_processes.NodeProcess("sim", ["sim", "--ros-args", "-p", "autostart:=false", "-p", "trial_index:=1",
                                              "-p", f"trial_steps:={STEPS}", "-p", "resend_period:=0.2"],
                                      tmp_path, DOMAIN_ID)
    probe = graph_processes.Probe(DOMAIN_ID)

    def run() -> tuple[dict, list, list, list]:
        tf = probe.record(tf2_msgs.TFMessage, "/tf", qos.TF)
        odom = probe.record(Odometry, "/odom")
        results = probe.record(DiagnosticArray, "/episode/result")
        cmd = probe.node.create_publisher(Twist, "/cmd_vel", qos.STREAM)
        hits: list[LaserScan] = []
        answered: set[int] = set()

        def answer(scan: LaserScan) -> None:
            stamp = m.ns_from_time(scan.header.stamp)
            if stamp in answered:  # a resend of the waiting step
                return
            answered.add(stamp)
            returns = any(math.isfinite(r) for r in scan.ranges)
            if returns:
                hits.append(scan)
            cmd.publish(m.twist_msg(0.0, 1.0) if hits else m.twist_msg(0.1, 0.0))

        probe.subscriptions.append(probe.node.create_subscription(LaserScan, "/ir", answer, qos.STREAM))
        assert probe.spin_until(lambda: probe.node.count_subscribers("/cmd_vel") >= 1
                                and probe.node.count_publishers("/tf") >= 1, 60), sim.stderr()[-2000:]
        state = json.loads(probe.trigger("/reset").message)
        assert probe.spin_until(lambda: bool(results), 120), sim.stderr()[-2000:]
        # The final state's odom and tf come just before the result; let the last of each land.
        probe.spin_until(lambda: len(stamps(tf)) == len(stamps(odom)) == STEPS + 1, 5)
        return state, tf, odom, hits

    yield run, probe
    probe.close()
    sim.stop()


def test_a_scan_point_lands_on_the_obstacle_through_tf(drive):
    """Every IR beam that returns, carried from base_link into odom through the /tf of its stamp,
    lies on a wall or cylinder of the trial (the reset's cylinders and the world's arena), within
    SURFACE_TOLERANCE; /tf's step-0 transform is the reset's pose; and /tf is Jazzy's type, with the
    QoS of tf2_ros's TransformBroadcaster (reliable, volatile)."""
    run, probe = drive
    state, tf, _odom, hits = run()
    transforms = {m.ns_from_time(t.header.stamp): t for msg in tf for t in msg.transforms}
    cylinders = np.asarray(state["cylinders"])
    start = transforms[m.result_start_ns(state)]  # step 0
    x, y, heading = state["pose"]
    assert to_odom(start, (0.0, 0.0, 0.0)) == pytest.approx((x, y, 0.0), abs=1e-12)
    assert to_odom(start, (1.0, 0.0, 0.0)) - (x, y, 0.0) == pytest.approx(
        (math.cos(heading), math.sin(heading), 0.0), abs=1e-12)
    points = 0
    headings = set()
    for scan in hits:
        transform = transforms[m.ns_from_time(scan.header.stamp)]
        assert (transform.header.frame_id, transform.child_frame_id) == (m.ODOM_FRAME, scan.header.frame_id)
        for i, r in enumerate(scan.ranges):
            if math.isfinite(r):
                angle = scan.angle_min + i * scan.angle_increment
                p = to_odom(transform, (r * math.cos(angle), r * math.sin(angle), 0.0))
                assert surface_gap(p, cylinders) < SURFACE_TOLERANCE, (scan.header.stamp, i, r, p)
                points += 1
        headings.add(round(2 * math.atan2(transform.transform.rotation.z, transform.transform.rotation.w), 1))
    assert points >= 50 and len(headings) >= 10, (points, headings)
    tf_pub = probe.node.get_publishers_info_by_topic("/tf")
    assert [(i.node_name, i.topic_type, str(i.topic_type_hash), i.qos_profile.reliability,
             i.qos_profile.durability) for i in tf_pub] == \
        [("sim", "tf2_msgs/msg/TFMessage", JAZZY_TF_HASH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)]


def test_tf_is_stamped_like_odom_and_carries_its_pose(drive):
    """One transform odom -> base_link for each odom stamp, the final state's too, with the same
    position and orientation."""
    run, _probe = drive
    state, tf, odom, _hits = run()
    assert all(len(msg.transforms) == 1 for msg in tf)
    dt = m.dt_ns(WORLD.dt)
    assert stamps(tf) == stamps(odom) == {m.result_start_ns(state) + k * dt for k in range(STEPS + 1)}
    transforms = {m.ns_from_time(msg.transforms[0].header.stamp): msg.transforms[0] for msg in tf}
    for o in odom:
        t = transforms[m.ns_from_time(o.header.stamp)]
        assert (t.header.frame_id, t.child_frame_id) == (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")
        p, q = o.pose.pose.position, o.pose.pose.orientation
        tr, rot = t.transform.translation, t.transform.rotation
        assert (tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w) == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def test_a_sim_without_tf2_msgs_says_so_and_runs(tmp_path):
    """Where tf2_msgs could not be built, the sim logs that it publishes no tf, and runs: its ir is
    on the graph, and no /tf."""
    shadow = tmp_path / "path" / "tf2_msgs"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text('raise ImportError("tf2_msgs was not built")\n')
    with open(tmp_path / "sim.err", "wb") as err:
        sim = subprocess.Popen([str(graph_processes.executable("sim"))], stdout=subprocess.DEVNULL, stderr=err,
                               env=graph_processes.node_env(DOMAIN_ID, PYTHONPATH=str(shadow.parent)))
    probe = graph_processes.Probe(DOMAIN_ID)
    said = "no tf2_msgs in this environment: the sim publishes no tf"
    try:
        assert probe.spin_until(lambda: probe.node.count_publishers("/ir") >= 1
                                and said in (tmp_path / "sim.err").read_text(), 60), (tmp_path / "sim.err").read_text()
        assert sim.poll() is None and probe.node.count_publishers("/tf") == 0
    finally:
        probe.close()
        graph_processes.stop(sim)


def bare_venv(tmp_path: Path, commands: tuple[str, ...]) -> tuple[Path, dict[str, str]]:
    """A venv of this interpreter with no tf2_msgs, and an environment whose PATH has only
    ``commands``: a machine without cmake or a compiler."""
    tools = tmp_path / "bin"
    tools.mkdir()
    for name in commands:
        (tools / name).symlink_to(shutil.which(name))
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").symlink_to(sys.executable)
    return venv, {"PATH": str(tools)}


def test_building_tf2_msgs_without_the_tools_says_what_is_missing(tmp_path):
    """scripts/build_tf2_msgs.sh on a machine without cmake or a compiler: one line naming them,
    the packages that bring them and how to build later, exit 3 (scripts/env.sh goes on without
    TF), nothing built."""
    venv, env = bare_venv(tmp_path, ("dirname",))  # the one command the script runs before its check
    done = subprocess.run(["/bin/bash", str(ROOT / "scripts" / "build_tf2_msgs.sh"), str(venv)],
                          env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, done.stderr
    assert done.stderr.count("\n") == 1 and "needs cmake cc c++" in done.stderr, done.stderr
    assert "apt-get install cmake g++" in done.stderr and f"then bash {ROOT}/scripts/build_tf2_msgs.sh" in done.stderr
    assert sorted(p.name for p in venv.rglob("*")) == ["bin", "python"]


@pytest.mark.skipif(not graph_processes.PIP_LAYOUT, reason=graph_processes.SCRIPTS_NEED_PIP_LAYOUT)
def test_env_sh_says_once_per_venv_that_tf2_msgs_cannot_be_built(tmp_path):
    """scripts/env.sh on such a machine: the line on the venv's first use, none on the next (so a
    script that sources env.sh stays quiet), and on both the caller's command runs."""
    venv, env = bare_venv(tmp_path, ("bash", "cat", "sha256sum", "cut", "dirname"))
    # This test run's packaging stamp: env.sh then installs nothing and goes straight to tf2_msgs.
    shutil.copy(Path(sys.prefix) / ".led_ros-installed", venv / ".led_ros-installed")
    env.update(LED_ROS_VENV=str(venv), LED_ROS_EXTRAS="ros")
    runs = [subprocess.run(["/bin/bash", "-c", f"source {ROOT / 'scripts' / 'env.sh'} && echo sourced"], env=env,
                           capture_output=True, text=True, timeout=60) for _ in range(2)]
    assert [(r.returncode, r.stdout) for r in runs] == [(0, "sourced\n")] * 2, runs
    assert runs[0].stderr.count("\n") == 1 and "building tf2_msgs needs cmake cc c++" in runs[0].stderr, runs[0]
    assert runs[1].stderr == ""
