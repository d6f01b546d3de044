"""The shell examples of msg_docs/, run line by line.

Each block is read from the Markdown file itself, so an edit to an example is what gets tested.
The ros2 CLI is not on the package registries, so its lines run through equivalents:

* ``ros2 run led_ros EXE ARGS`` runs ``<prefix>/lib/led_ros/EXE ARGS``, the file ``ros2 run``
  runs (``graph_processes.executable``);
* ``ros2 topic echo TOPIC`` is a subscription of the test's probe node;
* ``ros2 service call SERVICE std_srvs/srv/Trigger`` is a call from the probe;
* ``ros2 run teleop_twist_keyboard ...`` ("any Twist publisher on cmd_vel") is the probe
  publishing a Twist at 10 Hz for a few seconds;
* ``sleep N`` spins the probe for N seconds; ``led-ros ...`` runs the package's ``led-ros``.

A line ending in ``&`` runs in the background; a background node is stopped with SIGINT where the
text says Ctrl-C, and at the end otherwise.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist

import graph_processes
from deadlines import deadline
from domains import domain_id
from led_ros import messages as m
from led_ros.nodes import qos

DOCS = Path(__file__).resolve().parents[1] / "msg_docs"
DOMAIN_ID = domain_id("docs-examples")


def code_blocks(path: Path, language: str) -> dict[str, str]:
    """{the heading above it: text} of every fenced ``language`` block of a Markdown file."""
    blocks, heading = {}, ""
    for match in re.finditer(rf"^(#+ [^\n]*)$|^```{language}\n(.*?)^```$", path.read_text(), re.M | re.S):
        if match.group(1):
            heading = match.group(1).lstrip("# ").strip()
        else:
            blocks[heading] = match.group(2)
    return blocks


def commands(block: str) -> list[tuple[list[str], bool, str]]:
    """(argv, in the background?, comment) of each line of a shell block."""
    out = []
    for line in block.splitlines():
        code, _, comment = line.partition("#")
        code = code.strip()
        background = code.endswith("&")
        argv = shlex.split(code.rstrip("&"))
        if argv:
            out.append((argv, background, comment.strip()))
    return out


class Shell:
    """Runs a block's lines with the equivalents of the module docstring, in ``cwd``."""

    def __init__(self, cwd: Path) -> None:
        self.cwd = cwd
        self.probe = graph_processes.Probe(DOMAIN_ID, "docs_probe")
        self.background: dict[str, subprocess.Popen] = {}
        self.echoed: dict[str, list] = {}
        self.answers: dict[str, list] = {}

    def run(self, argv: list[str], background: bool) -> subprocess.CompletedProcess | None:
        if argv[:3] == ["ros2", "run", "led_ros"]:
            assert background, argv
            popen = graph_processes.start(argv[3], argv[3:], self.cwd, DOMAIN_ID, cwd=self.cwd)
            self.background[argv[3]] = popen
        elif argv[:3] == ["ros2", "topic", "echo"]:
            self.echoed[argv[3]] = self.probe.record(DiagnosticArray, argv[3])
        elif argv[:3] == ["ros2", "service", "call"]:
            assert argv[4] == "std_srvs/srv/Trigger", argv
            self.answers.setdefault(argv[3], []).append(self.probe.trigger(argv[3], timeout=30))
        elif argv[:2] == ["ros2", "run"] and argv[2] == "teleop_twist_keyboard":
            publisher = self.probe.node.create_publisher(Twist, "/cmd_vel", qos.STREAM)
            # A person starts teleop, then drives: the sim and a recorder have found the publisher.
            assert self.probe.spin_until(lambda: publisher.get_subscription_count() >= 1
                                         + ("record" in self.background), 30)
            for k in range(40):  # 4 s of a driver's commands, turning one way then the other
                publisher.publish(Twist(linear=Twist().linear.__class__(x=0.08),
                                        angular=Twist().angular.__class__(z=1.0 if k < 20 else -1.0)))
                self.sleep(0.1)
        elif argv[0] == "sleep":
            self.sleep(float(argv[1]))
        elif argv[0] == "led-ros":
            done = subprocess.run([str(graph_processes.executable("led-ros")), *argv[1:]], cwd=self.cwd,
                                  env=graph_processes.node_env(DOMAIN_ID), capture_output=True, text=True,
                                  timeout=600)
            assert done.returncode == 0, (argv, done.stderr[-2000:])
            return done
        else:
            raise AssertionError(f"no equivalent for {argv}")
        return None

    def sleep(self, seconds: float) -> None:
        self.probe.spin_until(lambda: False, seconds)

    def interrupt(self, exe: str) -> int:
        """Ctrl-C to a background node; its exit status."""
        popen = self.background.pop(exe)
        popen.send_signal(signal.SIGINT)
        return popen.wait(timeout=deadline(10))

    def close(self) -> None:
        for popen in self.background.values():
            graph_processes.stop(popen)
        self.probe.close()


@pytest.fixture
def shell(tmp_path):
    shell = Shell(tmp_path)
    yield shell
    shell.close()


def wait_for_nodes(shell: Shell, names: set[str]) -> None:
    """The nodes a block started are on the graph (start-up on a loaded machine can take longer
    than the block's sleep: the block is about the graph, not about this machine's speed)."""
    def up() -> bool:
        exited = {exe: p.returncode for exe, p in shell.background.items() if p.poll() is not None}
        assert not exited, (exited, {exe: (shell.cwd / f"{exe}.err").read_text()[-1000:] for exe in exited})
        return names <= {n for n, _ in shell.probe.node.get_node_names_and_namespaces()}

    assert shell.probe.spin_until(up, 60), names


def test_lockstep_demonstration_example(shell):
    lines = commands(code_blocks(DOCS / "topics.md", "bash")["Example: a demonstration in lockstep"])
    first_sleep = next(i for i, (argv, _, _) in enumerate(lines) if argv[0] == "sleep")
    for argv, background, _ in lines[:first_sleep]:
        shell.run(argv, background)
    wait_for_nodes(shell, {"sim", "demonstrator"})
    for argv, background, _ in lines[first_sleep:]:
        shell.run(argv, background)
    results = shell.echoed["/episode/result"]
    (reset,) = shell.answers["/reset"]
    assert reset.success and json.loads(reset.message)["trial"] == 3
    assert shell.probe.spin_until(lambda: len(results) == 1, 60), "the episode never ended"
    result = m.result_from_msg(results[0])
    assert (result["trial_seed"], result["trial"], result["steps"], result["reason"]) == (0, 3, 1500, "truncated")
    (status,) = shell.answers["/episode_status"]
    status = json.loads(status.message)
    assert status == result or status["reason"] == "running"  # (the block's 3 s, on a loaded machine)
    # The JSON shown in "episode/result" has exactly the keys and types a result has.
    shown = json.loads(code_blocks(DOCS / "topics.md", "json")["`episode/result`: one DiagnosticStatus"])
    assert {k: type(v) for k, v in shown.items()} == {k: type(v) for k, v in result.items()}


def test_recording_a_human_driving_example(shell):
    lines = commands(code_blocks(DOCS / "recording.md", "bash")["Recording a human driving the sim"])
    assert [argv[:2] for argv, _, _ in lines] == [["ros2", "run"]] * 3 + [["led-ros", "plot-bag"],
                                                                           ["led-ros", "train"]]
    for argv, background, _ in lines[:2]:
        shell.run(argv, background)
    wait_for_nodes(shell, {"sim", "record"})
    assert shell.probe.spin_until(lambda: shell.probe.subscribers_by("/ir", "record") == 1, 60)
    shell.run(*lines[2][:2])  # the driver
    assert "Ctrl-C ends and finishes the file" in lines[1][2]
    assert shell.interrupt("record") == 0
    bag = shell.cwd / "bags" / "me_driving"
    assert (bag / "metadata.yaml").is_file()
    plotted = shell.run(*lines[3][:2])
    assert (shell.cwd / "bags" / "me_driving.png").stat().st_size > 0, plotted.stdout
    trained = shell.run(*lines[4][:2])
    assert (shell.cwd / "runs" / "exploration-d-offline-seed1" / "best.npz").is_file(), trained.stdout[-2000:]
    # It learned from the driver's commands, one pair per realtime step driven (4 s at 20 Hz).
    pairs = re.search(r"learning from (\d+) recorded \(sensors, cmd_vel\) pairs", trained.stdout + trained.stderr)
    assert pairs and int(pairs.group(1)) >= 40, (trained.stdout + trained.stderr)[:2000]


def test_cut_short_warning_example(tmp_path):
    """recording.md's warning line is what a tool prints for a file cut short (its numbers aside)."""
    text = (DOCS / "recording.md").read_text()
    shown = re.search(r"^```\n(led-ros: warning: DIR/DIR_0\.mcap was cut short .*)\n```$", text, re.M).group(1)
    pattern = re.escape(shown).replace("DIR", "cut")
    pattern = re.sub(r"\d+", r"\\d+", pattern)
    sample = DOCS.parent / "bags" / "sample_exploration_demonstrator" / "sample_exploration_demonstrator_0.mcap"
    data = sample.read_bytes()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut_0.mcap").write_bytes(data[: len(data) * 2 // 3])
    done = subprocess.run([str(graph_processes.executable("led-ros")), "plot-bag", "cut"], cwd=tmp_path,
                          env=graph_processes.node_env(DOMAIN_ID), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert re.fullmatch(pattern, done.stderr.strip().splitlines()[0]), (pattern, done.stderr)


def test_every_relative_link_of_the_docs_resolves():
    """README.md, docs/ and msg_docs/ link each other and the code by relative paths; a moved or
    renamed file must not leave a link pointing nowhere (anchors are not checked)."""
    root = Path(__file__).resolve().parents[1]
    pages = [root / "README.md", *sorted((root / "docs").rglob("*.md")), *sorted((root / "msg_docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            path = target.split("#")[0]
            if path and not re.match(r"[a-z]+:", path) and not (page.parent / path).exists():
                broken.append(f"{page.relative_to(root)}: {target}")
    assert len(pages) > 5 and not broken, broken
