"""The bad-input suite: every command of the project refuses bad input the same way.

The promise: exit status 2, exactly one short line on stderr naming the problem (no traceback,
nothing on stdout; a user's value in it cut to about 80 characters), and nothing written or
overwritten: an --out that did not exist is not created, and the working directory with every file
the case set up in it is byte-for-byte unchanged.

One table, ``CASES``: each case names its command family, builds its input files and argv in a
fresh ``tmp_path`` (the working directory of the run), the words its one line must contain, and the
paths that must not exist afterwards.  Every case runs the real executable in a subprocess:
``python -m led_ros`` (conftest's ``cli_command``), the installed nodes
(``<prefix>/lib/led_ros/learner``, ``sim``, ``record``: what ``ros2 run led_ros ...`` runs) and
``scripts/train.sh``.  All of them get one ROS domain of their own (test/domains.py) with DDS on
loopback, but for the cases whose bad input is the domain id itself.

Inputs that are refused with a good message elsewhere too are in test_cli.py, test_learner.py and
test_study.py; these are the ones a user meets, one of a kind each, across every command.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from conftest import cli_command, snapshot, tiny
from domains import domain_id
from graph_processes import AMENT_PREFIX_PATH, PIP_LAYOUT, SCRIPTS_NEED_PIP_LAYOUT, executable
from recordings import rerecord

ROOT = Path(__file__).resolve().parents[1]
LEARNER = executable("learner")  # what ros2 run led_ros learner runs, in either install layout
SIM = executable("sim")
RECORD = executable("record")
TRAIN_SH = ROOT / "scripts" / "train.sh"
TIMEOUT = 30.0  # s; a bad input is refused in about one; a missed one would train or benchmark
LONGEST_LINE = 1000  # characters: a line names the problem and the choices, and cuts a user's value to 80

LED_ROS_ERROR = r"led-ros: error: "
LEARNER_ERROR = r"\[ERROR\] \[\d+\.\d+\] \[learner\]: "
SCRIPT_ERROR = r"train\.sh: "
ENV_SH_ERROR = r"led_ros: "  # scripts/env.sh, which every script sources first
NODE_ARGS_ERROR = r"learner: error: "  # bad --ros-args, refused before rclpy starts (and its logging)
NODE_ERROR = r"\w+: error: "  # the other nodes, likewise
FAMILIES = ("train", "evaluate", "reproduce", "study", "plot-bag", "bench", "learner", "nodes", "scripts")


# --- building a case's input ------------------------------------------------------------------------


class Where:
    """The case's working directory: files to put in it, and the session's trained run to copy."""

    def __init__(self, root: Path, request: pytest.FixtureRequest) -> None:
        self.root = root
        self._request = request

    def file(self, name: str, content: str | bytes) -> str:
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        return name

    def config(self, name: str, **overrides) -> str:
        """The tiny config (a run of well under a second, should a check be missed) with overrides."""
        return self.file(name, yaml.safe_dump(tiny(**overrides), sort_keys=False))

    def dir(self, name: str) -> str:
        (self.root / name).mkdir(parents=True)
        return name

    def run(self, name: str = "run") -> str:
        """A copy of conftest's session run (a finished tiny E&D run, its bags/best recording too)."""
        shutil.copytree(self._request.getfixturevalue("trained_run"), self.root / name)
        return name

    def cut(self, name: str, source: str, size: int) -> str:
        """``source``'s first ``size`` bytes as ``name`` (a file cut short)."""
        return self.file(name, (self.root / source).read_bytes()[:size])

    def abs(self, name: str) -> str:
        return str(self.root / name)

    def rerecorded(self, name: str, source: str, **changes: bool) -> str:
        """``source``'s messages recorded again as ``name``, changed (``recordings.rerecord``)."""
        rerecord(self.root / source, self.root / name, **changes)
        return name


def led(*args: object) -> list[str]:
    return cli_command(*args)


LEARNER_DEFAULTS = {"config": "tiny.yaml", "out": "out", "exit_when_done": "true", "show_every": "0"}


def learner(w: Where, *params: str, ros: tuple[str, ...] = ()) -> list[str]:
    """The learner with ``-p`` ``params``; the tiny config, out:=out, exit_when_done:=true and
    show_every:=0 for those not named, so a missed check ends in about a second."""
    named = {p.split(":=", 1)[0] for p in params}
    defaults = [f"{k}:={v}" for k, v in LEARNER_DEFAULTS.items() if k not in named]
    if "config" not in named:
        w.config("tiny.yaml")
    argv = [str(LEARNER), "--ros-args", *ros]
    for p in [*params, *defaults]:
        argv += ["-p", p]
    return argv


def script(*args: str) -> list[str]:
    return ["bash", str(TRAIN_SH), *args]


@dataclasses.dataclass(frozen=True)
class Case:
    family: str
    build: Callable[[Where], list[str]]  # writes the case's input files; returns its argv
    words: tuple[str, ...]  # in the one line
    unwritten: tuple[str, ...] = ("out",)  # paths (relative to the working directory) never created
    prefix: str | None = None  # regex the line starts with (default: the family's)
    env: tuple[tuple[str, str], ...] = ()  # (name, value) over the suite's environment

    def line_prefix(self) -> str:
        if self.prefix is not None:
            return self.prefix
        prefixes = {"learner": LEARNER_ERROR, "nodes": NODE_ERROR, "scripts": SCRIPT_ERROR}
        return prefixes.get(self.family, LED_ROS_ERROR)


def case(family: str, build: Callable[[Where], list[str]], *words: str, **kwargs) -> Case:
    return Case(family, build, words, **kwargs)


MCAP = "run/bags/best/best_0.mcap"  # the session run's recording of its best controller
BAG = "run/bags/best"
# Nine levels of nine aliases under a known key, 400 bytes: 9**9 strings once expanded.
ALIAS_BOMB = "iterations:\n" + '  - &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n' + "".join(
    f"  - &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]\n" for k in range(1, 9))

CASES = {
    # --- led-ros train ---------------------------------------------------------------------------
    "train --seed 99999999999999999999999": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--seed", "99999999999999999999999",
                               "--out", "out"),
        "argument --seed", "2**63 - 1", "got 99999999999999999999999"),
    "train --seed 1.5": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--seed", "1.5", "--out", "out"),
        "argument --seed", "expected an integer", "'1.5'"),
    "train seed 2**63 in the config": case(
        "train", lambda w: led("train", "--config", w.config("seed63.yaml", seed=2**63), "--out", "out"),
        "seed must be an integer from 0 to 2**63 - 1", "got 9223372036854775808"),
    "train seed 1.5 in the config": case(
        "train", lambda w: led("train", "--config", w.config("seedf.yaml", seed=1.5), "--out", "out"),
        "seed must be an integer", "got 1.5"),
    "train world.dt .inf in the config": case(
        "train", lambda w: led("train", "--config", w.config("dt.yaml", world={"dt": float("inf")}), "--out", "out"),
        "world.dt must be a finite number", "got inf"),
    "train xnes.eta_ind .nan in the config": case(
        "train", lambda w: led("train", "--config", w.config("eta.yaml", xnes={"eta_ind": float("nan")}),
                               "--out", "out"),
        "xnes.eta_ind must be a finite number", "got nan"),
    "train iterations 'three' in the config": case(
        "train", lambda w: led("train", "--config", w.config("three.yaml", iterations="three"), "--out", "out"),
        "iterations must be an integer", "'three'"),
    "train iterations 2**63 in the config": case(
        "train", lambda w: led("train", "--config", w.config("huge.yaml", iterations=2**63), "--out", "out"),
        "iterations must be a positive integer up to 2**31 - 1", "got 9223372036854775808"),
    "train a 10000-character task in the config (cut to 80 in the line)": case(
        "train", lambda w: led("train", "--config", w.file("long.yaml", f"task: {'x' * 10_000}\n"), "--out", "out"),
        "unknown task 'xxxxxxxxxx", "...", "valid choices: exploration"),
    "train a config file of 50 MB": case(
        "train", lambda w: led("train", "--config", w.file("big.yaml", f"task: {'x' * 50_000_000}\n"), "--out", "out"),
        "config big.yaml is larger than 1 MiB: not a led_ros YAML file"),
    "train iterations a 5000-digit hex integer in the config": case(
        "train",
        lambda w: led("train", "--config", w.file("hex.yaml", f"iterations: 0x{'f' * 5000}\n"), "--out", "out"),
        "iterations must be a positive integer up to 2**31 - 1", "got <an integer of 20000 bits>"),
    "train xnes: null in the config": case(
        "train", lambda w: led("train", "--config", w.config("null.yaml", xnes=None), "--out", "out"),
        "xnes must be a mapping", "NoneType"),
    "train unknown key world.nope in the config": case(
        "train", lambda w: led("train", "--config", w.config("nope.yaml", world={"nope": 1}), "--out", "out"),
        "unknown config key world.nope", "trial_steps", "dt"),
    "train config indented with a tab": case(
        "train", lambda w: led("train", "--config", w.file("tab.yaml", "iterations: 3\nworld:\n\ttrial_steps: 60\n"),
                               "--out", "out"),
        "config tab.yaml is not valid YAML"),
    "train an alias bomb under iterations: in the config": case(
        "train", lambda w: led("train", "--config", w.file("bomb.yaml", ALIAS_BOMB), "--out", "out"),
        "config bomb.yaml is not valid YAML", "found the alias *l0", "(line 3, column"),
    "train task: twice in the config": case(
        "train", lambda w: led("train", "--config", w.file("twice.yaml", "task: exploration\niterations: 2\n"
                                                                        "task: positioning\n"), "--out", "out"),
        "config twice.yaml is not valid YAML", "found the key 'task' twice (line 3, column 1)"),
    "train --config a directory": case(
        "train", lambda w: led("train", "--config", f"{w.dir('configs')}/", "--out", "out"),
        "cannot read config configs", "Is a directory"),
    # A name is a shipped config's only: ./positioning is the user's directory, never the shipped one.
    "train --config ./positioning, a directory": case(
        "train", lambda w: led("train", "--config", f"./{w.dir('positioning')}", "--out", "out"),
        "cannot read config positioning", "Is a directory"),
    "train --config a name no task ships, with a file of that name here": case(
        "train", lambda w: led("train", "--config", w.config("swimming"), "--out", "out"),
        "no shipped config is named 'swimming'", "shipped: exploration, positioning", "./swimming"),
    "train --iterations 0": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--iterations", "0", "--out", "out"),
        "argument --iterations", "positive integer", "got 0"),
    "train --threads 0": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--threads", "0", "--out", "out"),
        "argument --threads", "positive integer", "got 0"),
    "train --task swimming": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--task", "swimming", "--out", "out"),
        "argument --task", "'swimming'", "exploration", "positioning"),
    "train --condition E&D": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--condition", "E&D", "--out", "out"),
        "argument --condition", "'E&D'", "d-then-e"),
    "train unknown flag --sed": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--sed", "3", "--out", "out"),
        "unrecognized arguments: --sed 3"),
    "train --out an existing file": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--out", w.file("notes", "mine\n")),
        "--out notes exists and is not a directory"),
    "train --out a user's directory with a progress.csv": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--out",
                               w.file("mine/progress.csv", "iteration,best\n1,2\n").split("/")[0]),
        "mine is not empty and is not a led_ros run directory", "--force"),
    "train empty checkpoint.npz in an unfinished run": case(
        "train", lambda w: (w.run(), (w.root / "run/summary.json").unlink(), w.file("run/checkpoint.npz", b""),
                            led("train", "--config", "run/config.yaml", "--out", "run"))[-1],
        "run/checkpoint.npz is damaged or not a led_ros checkpoint", "EOFError", "move it away"),
    "train --demonstrations an .mcap cut to 10 bytes": case(
        "train", lambda w: (w.run(), led("train", "--config", w.config("c.yaml"), "--demonstrations",
                                         w.cut("cut.mcap", MCAP, 10), "--out", "out"))[-1],
        "cut.mcap is not a readable MCAP file", "ends inside a record"),
    "train --demonstrations a recording whose header stamps are all 0": case(
        "train", lambda w: (w.run(), led("train", "--config", w.config("c.yaml"), "--demonstrations",
                                         w.rerecorded("unstamped", BAG, zero_stamps=True), "--out", "out"))[-1],
        "unstamped yields only 3 (sensors, teaching_input) pairs from 180 observations",
        "177 repeat the stamp of the one before", "use --allow-few-pairs"),
    "train --allow-few-pairs without --demonstrations": case(
        "train", lambda w: led("train", "--config", w.config("c.yaml"), "--allow-few-pairs", "--out", "out"),
        "demonstration.allow_few_pairs (--allow-few-pairs) applies only with demonstration.recording"),
    # --- led-ros evaluate ------------------------------------------------------------------------
    "evaluate --controller a text file": case(
        "evaluate", lambda w: led("evaluate", "--controller", w.file("notes.txt", "hello\n"), "--trials", "2"),
        "controller file notes.txt is not an .npz file"),
    "evaluate --controller an empty directory": case(
        "evaluate", lambda w: led("evaluate", "--controller", w.dir("controllers"), "--trials", "2"),
        "controller controllers is a directory, not a controller file"),
    "evaluate --controller a missing file": case(
        "evaluate", lambda w: led("evaluate", "--controller", "absent.npz", "--trials", "2"),
        "controller file absent.npz does not exist"),
    "evaluate --task positioning on an exploration controller": case(
        "evaluate", lambda w: led("evaluate", "--task", "positioning", "--controller",
                                  f"{w.run()}/best.npz", "--trials", "2"),
        "run/best.npz", "trained on task 'exploration', not 'positioning'"),
    "evaluate --protocol zigzag": case(
        "evaluate", lambda w: led("evaluate", "--controller", "demonstrator", "--protocol", "zigzag"),
        "argument --protocol", "'zigzag'", "systematic"),
    "evaluate --trials 1.5": case(
        "evaluate", lambda w: led("evaluate", "--controller", "demonstrator", "--trials", "1.5"),
        "argument --trials", "positive integer", "'1.5'"),
    "evaluate --record an existing file": case(
        "evaluate", lambda w: led("evaluate", "--controller", "demonstrator", "--trials", "1",
                                  "--record", w.file("rec", "mine\n")),
        "cannot record into rec", "not a directory"),
    "evaluate --record a user's directory of notes": case(
        "evaluate", lambda w: led("evaluate", "--controller", "demonstrator", "--trials", "1",
                                  "--record", w.file("notes/todo.txt", "mine\n").split("/")[0]),
        "notes already exists and is not empty", "--force"),
    # --- led-ros reproduce -----------------------------------------------------------------------
    "reproduce --out an existing file": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--out", w.file("report", "mine\n")),
        "--out report exists and is not a directory"),
    "reproduce --jobs 0": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--jobs", "0", "--out", "out"),
        "argument --jobs", "positive integer", "got 0"),
    "reproduce --address without --executor ray": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--address", "127.0.0.1:6379", "--out", "out"),
        "--address needs --executor ray"),
    "reproduce --out below a regular file": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--out", f"{w.file('blocker', 'mine')}/out"),
        "cannot write in --out blocker/out", "Not a directory (ENOTDIR)"),
    "reproduce --out a user's directory": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--out", w.file("mine/results.json", "{}").split("/")[0]),
        "mine is not empty and is not a led_ros campaign directory"),
    "reproduce --out a campaign dir holding a user's run directory": case(
        "reproduce", lambda w: led("reproduce", "--quick", "--jobs", "1", "--out",
                                   w.file("camp/led_ros-campaign.json", '{"format": 2, "files": []}').split("/")[0]
                                   if w.file("camp/runs/exploration-ed-seed1/progress.csv", "mine\n") else ""),
        "run exploration-ed-seed1", "not a led_ros run directory"),
    # --- led-ros study ---------------------------------------------------------------------------
    "study a spec file that does not exist": case(
        "study", lambda w: led("study", "absent-spec.yaml", "--quick", "--out", "out"),
        "cannot read study spec absent-spec.yaml", "No such file or directory"),
    "study a spec with an unknown key": case(
        "study", lambda w: led("study", w.file("spec.yaml", "readings: [{label: a}]\nreplicas: 3\n"), "--quick",
                               "--out", "out"),
        "unknown study key replicas", "replications"),
    "study a spec with readings: twice": case(
        "study", lambda w: led("study", w.file("twice.yaml", "readings: [{label: a}]\nreadings: [{label: b}]\n"),
                               "--quick", "--out", "out"),
        "study spec twice.yaml is not valid YAML", "found the key 'readings' twice (line 2, column 1)"),
    "study a spec that is a list": case(
        "study", lambda w: led("study", w.file("list.yaml", "- 1\n- 2\n"), "--quick", "--out", "out"),
        "list.yaml must be a mapping"),
    "study a reading setting world.dt .inf": case(
        "study", lambda w: led("study", w.file("inf.yaml", "readings: [{label: a, set: {world.dt: .inf}}]\n"),
                               "--quick", "--out", "out"),
        "study reading 'a'", "world.dt must be a finite number", "got inf"),
    "study replications 2.5": case(
        "study", lambda w: led("study", w.file("half.yaml", "replications: 2.5\nreadings: [{label: a}]\n"),
                               "--quick", "--out", "out"),
        "study replications must be a positive integer", "got 2.5"),
    "study --out an existing file": case(
        "study", lambda w: led("study", w.file("ok.yaml", "tasks: [exploration]\nconditions: [e]\n"
                                                          "readings: [{label: a}]\n"),
                               "--quick", "--out", w.file("studied", "mine\n")),
        "--out studied exists and is not a directory"),
    "study --out below a regular file": case(
        "study", lambda w: led("study", w.file("ok.yaml", "tasks: [exploration]\nconditions: [e]\n"
                                                          "readings: [{label: a}]\n"),
                               "--quick", "--out", f"{w.file('blocker', 'mine')}/out"),
        "cannot write in --out blocker/out", "Not a directory (ENOTDIR)"),
    # --- led-ros plot-bag ------------------------------------------------------------------------
    "plot-bag a bag that does not exist": case(
        "plot-bag", lambda w: led("plot-bag", "absent-bag"),
        "absent-bag does not exist", unwritten=("absent-bag", "absent-bag.png")),
    "plot-bag a text file": case(
        "plot-bag", lambda w: led("plot-bag", w.file("notes.mcap", "not a recording\n")),
        "notes.mcap is not an MCAP file", unwritten=("notes.png",)),
    "plot-bag an .mcap cut to 10 bytes": case(
        "plot-bag", lambda w: (w.run(), led("plot-bag", w.cut("cut.mcap", MCAP, 10)))[-1],
        "cut.mcap is not a readable MCAP file", "ends inside a record", unwritten=("cut.png",)),
    "plot-bag an .mcap cut to 3000 bytes": case(
        "plot-bag", lambda w: (w.run(), led("plot-bag", w.cut("cut.mcap", MCAP, 3000)))[-1],
        "cut.mcap lacks the topic odom", "was cut short", "recovered 0 messages", unwritten=("cut.png",)),
    "plot-bag --out x.txt": case(
        "plot-bag", lambda w: (w.run(), led("plot-bag", MCAP, "--out", "x.txt"))[-1],
        "--out x.txt: plot-bag writes PNG files (.png), not .txt", unwritten=("x.txt", "x.png")),
    "plot-bag --namespace of no robot in it": case(
        "plot-bag", lambda w: (w.run(), led("plot-bag", MCAP, "--namespace", "/robot9", "--out", "out.png"))[-1],
        "lacks the topic /robot9/odom", "recorded: ", "/odom", unwritten=("out.png",)),
    # --- led-ros bench ---------------------------------------------------------------------------
    "bench --seconds inf": case(
        "bench", lambda w: led("bench", "--seconds", "inf"), "--seconds", "(0, 3600)", "got inf"),
    "bench --seconds -1": case(
        "bench", lambda w: led("bench", "--seconds", "-1"), "--seconds", "(0, 3600)", "got -1.0"),
    "bench --seconds nan": case(
        "bench", lambda w: led("bench", "--seconds", "nan"), "--seconds", "(0, 3600)", "got nan"),
    "bench --seconds 1e400 (overflows to inf)": case(
        "bench", lambda w: led("bench", "--seconds", "1e400"), "--seconds", "(0, 3600)", "got inf"),
    "bench with ROS_DOMAIN_ID=abc (refused before any timing)": case(
        "bench", lambda w: led("bench", "--seconds", "0.1"), "ROS_DOMAIN_ID='abc' is not a ROS domain id",
        "from 0 to 101", env=(("ROS_DOMAIN_ID", "abc"),)),
    "bench --profile-run of no condition": case(
        "bench", lambda w: led("bench", "--profile-run", "evolve", "exploration"), "--profile-run",
        "unknown condition 'evolve'", "valid conditions: e, d-offline"),
    "bench --profile-run on no task": case(
        "bench", lambda w: led("bench", "--profile-run", "e", "mazes"), "--profile-run", "unknown task 'mazes'",
        "valid tasks: exploration"),
    "bench --profile-run d-then-e of one iteration": case(
        "bench", lambda w: led("bench", "--profile-run", "d-then-e", "exploration", "--iterations", "1"),
        "condition d-then-e needs iterations >= 2", "got 1"),
    "bench --iterations without --profile-run": case(
        "bench", lambda w: led("bench", "--iterations", "3"), "--iterations only applies with --profile-run"),
    # --- the learner node ------------------------------------------------------------------------
    "learner seed:=-4": case(
        "learner", lambda w: learner(w, "seed:=-4"), "seed out of range", "value: -4"),
    "learner seed:=1.5": case(
        "learner", lambda w: learner(w, "seed:=1.5"), "parameter 'seed'", "'1.5'", "expecting type 'INTEGER'"),
    "learner seed:=2**63": case(
        "learner", lambda w: learner(w, f"seed:={2**63}"), "parameter 'seed'", "expecting type 'INTEGER'"),
    "learner iterations:=-3": case(
        "learner", lambda w: learner(w, "iterations:=-3"), "iterations out of range", "value: -3"),
    "learner threads:=5000": case(
        "learner", lambda w: learner(w, "threads:=5000"), "threads out of range", "Max: 1024", "value: 5000"),
    "learner backend:=warp": case(
        "learner", lambda w: learner(w, "backend:=warp"), "unknown backend 'warp'", "fast, graph"),
    "learner sim_timeout:=.inf": case(
        "learner", lambda w: learner(w, "sim_timeout:=.inf"), "sim_timeout must be a positive number", "got inf"),
    "learner sim_timeout:=0.0": case(
        "learner", lambda w: learner(w, "sim_timeout:=0.0"), "sim_timeout must be a positive number", "got 0.0"),
    "learner show_every:=-1": case(
        "learner", lambda w: learner(w, "show_every:=-1"), "show_every out of range", "value: -1"),
    "learner condition:=sideways": case(
        "learner", lambda w: learner(w, "condition:=sideways"), "unknown condition 'sideways'", "d-then-e"),
    "learner config:= a file that does not exist": case(
        "learner", lambda w: learner(w, "config:=absent.yaml"), "cannot read config absent.yaml",
        "No such file or directory"),
    "learner config:= a file with an unknown key": case(
        "learner", lambda w: learner(w, f"config:={w.file('pretty.yaml', 'pretty: yes')}"),
        "unknown config key pretty", "iterations"),
    "learner out:= an existing file": case(
        "learner", lambda w: learner(w, f"out:={w.file('notes', 'mine')}"),
        "--out notes exists and is not a directory"),
    "learner truncated checkpoint.npz in an unfinished run": case(
        "learner", lambda w: (w.run(), (w.root / "run/summary.json").unlink(),
                              w.cut("run/checkpoint.npz", "run/checkpoint.npz", 500),
                              learner(w, "config:=run/config.yaml", "out:=run"))[-1],
        "run/checkpoint.npz is damaged or not a led_ros checkpoint", "BadZipFile", "move it away"),
    "learner --params-file that does not exist": case(
        "learner", lambda w: learner(w, ros=("--params-file", "absent-params.yaml")),
        "Couldn't parse params file", "absent-params.yaml", "Error opening YAML file", prefix=NODE_ARGS_ERROR),
    "learner --params-file that is not valid YAML": case(
        "learner", lambda w: learner(w, ros=("--params-file", w.file("params.yaml", "learner: {ros__parameters: [\n"))),
        "Couldn't parse params file", "params.yaml", prefix=NODE_ARGS_ERROR),
    "learner unknown parameter iteration:=2 (a typo)": case(
        "learner", lambda w: learner(w, "iteration:=2"), "unknown parameter 'iteration'", "iterations"),
    # ROS 2's safe domain ids are 0-101: rcl gave "abc" a 25-line traceback, Fast DDS 300 coloured lines.
    # (Ids a missed check would run DDS on, -1 for domain 0 or 232, are test_the_domain_id_rule's.)
    "learner with ROS_DOMAIN_ID=300": case(
        "learner", lambda w: learner(w), "ROS_DOMAIN_ID='300' is not a ROS domain id", "from 0 to 101",
        prefix=NODE_ARGS_ERROR, env=(("ROS_DOMAIN_ID", "300"),)),
    # --- the other nodes (ros2 run led_ros sim, record, ...) ----------------------------------------
    "sim with ROS_DOMAIN_ID=abc": case(
        "nodes", lambda w: [str(SIM)], "sim: error: ROS_DOMAIN_ID='abc' is not a ROS domain id", "from 0 to 101",
        env=(("ROS_DOMAIN_ID", "abc"),)),
    "record with ROS_DOMAIN_ID=300": case(
        "nodes", lambda w: [str(RECORD), "out"], "record: error: ROS_DOMAIN_ID='300' is not a ROS domain id",
        env=(("ROS_DOMAIN_ID", "300"),)),
    # --- scripts/train.sh ------------------------------------------------------------------------
    "train.sh --unknown-flag": case(
        "scripts", lambda w: script("--out", w.abs("out"), "--unknown-flag"),
        "unknown argument --unknown-flag", "--ros-args"),
    "train.sh --seed with no value": case(
        "scripts", lambda w: script("--out", w.abs("out"), "--seed"), "--seed needs a value"),
    "train.sh --iterations 0": case(
        "scripts", lambda w: script("--config", w.abs(w.config("c.yaml")), "--out", w.abs("out"), "--iterations", "0"),
        "iterations must be a positive integer, got 0", prefix=LEARNER_ERROR),
    "train.sh --condition x": case(
        "scripts", lambda w: script("--config", w.abs(w.config("c.yaml")), "--out", w.abs("out"), "--condition", "x"),
        "unknown condition 'x'", prefix=LEARNER_ERROR),
    "train.sh with LED_ROS_DOMAIN_ID=abc": case(
        "scripts", lambda w: script("--out", w.abs("out")), "LED_ROS_DOMAIN_ID=abc is not a ROS domain id",
        "from 0 to 101", prefix=ENV_SH_ERROR, env=(("LED_ROS_DOMAIN_ID", "abc"),)),
    "train.sh with LED_ROS_DOMAIN_ID=300": case(
        "scripts", lambda w: script("--out", w.abs("out")), "LED_ROS_DOMAIN_ID=300 is not a ROS domain id",
        prefix=ENV_SH_ERROR, env=(("LED_ROS_DOMAIN_ID", "300"),)),
    "train.sh --ros-args --params-file that does not exist": case(
        "scripts", lambda w: script("--config", w.abs(w.config("c.yaml")), "--out", w.abs("out"),
                                    "--ros-args", "--params-file", w.abs("absent-params.yaml")),
        "absent-params.yaml", prefix=NODE_ARGS_ERROR),
}


# --- running a case ---------------------------------------------------------------------------------


def base_env() -> dict[str, str]:
    domain = str(domain_id("bad-input"))
    env = dict(os.environ)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=domain,
               AMENT_PREFIX_PATH=AMENT_PREFIX_PATH, PYTHONDONTWRITEBYTECODE="1",
               PYTHONUNBUFFERED="1",
               # the scripts: this test run's venv (as in test_scripts.py) and the same ROS domain
               LED_ROS_VENV=sys.prefix, LED_ROS_DOMAIN_ID=domain)
    return env


def run(argv: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run to completion in its own process group; on a timeout kill the whole group (a campaign's
    workers too) and fail."""
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"still running after {TIMEOUT:.0f} s: {argv}\n{err[-2000:]}")
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def tree(root: Path) -> tuple[dict[str, tuple[bytes, int]], list[str]]:
    """Every file's bytes and mtime (conftest.snapshot) and every path, directories included."""
    return snapshot(root), sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("entry", list(CASES.values()), ids=list(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(entry: Case, tmp_path, request):
    if entry.family == "scripts" and not PIP_LAYOUT:
        pytest.skip(SCRIPTS_NEED_PIP_LAYOUT)
    w = Where(tmp_path, request)
    argv = entry.build(w)
    before = tree(tmp_path)
    result = run(argv, tmp_path, {**base_env(), **dict(entry.env)})
    output = result.stdout + result.stderr
    assert "Traceback" not in output, output[-3000:]
    assert result.returncode == 2, (result.returncode, output[-3000:])
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr[-3000:]
    assert result.stdout == "", result.stdout[-3000:]
    line = lines[0]
    assert len(line) <= LONGEST_LINE, line[:3000]
    assert re.match(entry.line_prefix(), line), line
    for word in entry.words:
        assert word in line, (word, line)
    for name in entry.unwritten:
        assert not (tmp_path / name).exists(), name
    assert tree(tmp_path) == before


@pytest.mark.parametrize("recording,flags", [
    (dict(finished=False), ("--quiet",)),  # the interrupted recording's "cut short" warning
    (dict(zero_stamps=True), ("--quiet", "--allow-few-pairs")),  # the warning the opt-in leaves
], ids=["cut short", "few pairs allowed"])
def test_quiet_training_still_warns_about_its_demonstrations(recording, flags, tmp_path, request):
    """A usable recording with something to say: training runs (exit 0, the summary on stdout),
    and --quiet silences the progress, never the warning (one line on stderr)."""
    w = Where(tmp_path, request)
    w.run()
    argv = led("train", "--condition", "d-offline", "--iterations", "1", "--config", w.config("c.yaml"),
               "--demonstrations", w.rerecorded("demo", BAG, **recording), "--out", "out", *flags)
    result = run(argv, tmp_path, base_env())
    assert result.returncode == 0, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("led-ros: warning: "), result.stderr[-3000:]
    assert ("was cut short" if "finished" in recording else "yields only 3") in lines[0], lines[0]
    assert json.loads(result.stdout)["demonstration_steps"] > 0


def test_the_table_covers_every_command_with_distinct_inputs(tmp_path, request):
    """At least 25 distinct bad inputs across every command family; no two the same (argv, input
    files and environment)."""
    assert len(CASES) >= 25, len(CASES)
    families = {name: entry.family for name, entry in CASES.items()}
    assert set(families.values()) == set(FAMILIES)
    for family in FAMILIES:
        assert sum(f == family for f in families.values()) >= (3 if family in ("train", "learner") else 2), family
    inputs = {}
    for k, (name, entry) in enumerate(CASES.items()):
        root = tmp_path / str(k)
        root.mkdir()
        argv = [a.replace(str(root), "<tmp>") for a in entry.build(Where(root, request))]
        files = frozenset((path, data) for path, (data, _) in snapshot(root).items())
        inputs.setdefault((tuple(argv), files, entry.env), []).append(name)
    assert [names for names in inputs.values() if len(names) > 1] == []
    assert all(entry.words for entry in CASES.values())


# --- the domain id rule, for ids a missed check would start DDS on ---------------------------------

DOMAIN_IDS = [("0", True), ("42", True), ("101", True), ("", True),  # empty: unset, to rcl and to env.sh
              ("102", False), ("232", False), ("-1", False), ("042", False), ("0x2a", False), (" 42", False),
              ("4\n2", False)]


@pytest.mark.parametrize("value, valid", DOMAIN_IDS)
def test_the_nodes_take_ros_2s_safe_domain_ids_only(value, valid):
    from led_ros.errors import UsageError
    from led_ros.nodes._ros import check_domain_id

    if valid:
        check_domain_id({"ROS_DOMAIN_ID": value})
    else:
        with pytest.raises(UsageError, match=r"^ROS_DOMAIN_ID=.* is not a ROS domain id: use an integer from 0 to 101"):
            check_domain_id({"ROS_DOMAIN_ID": value})


@pytest.mark.skipif(not PIP_LAYOUT, reason=SCRIPTS_NEED_PIP_LAYOUT)
@pytest.mark.parametrize("value, valid", DOMAIN_IDS)
def test_env_sh_takes_ros_2s_safe_domain_ids_only(tmp_path, value, valid):
    env = {**base_env(), "LED_ROS_DOMAIN_ID": value}
    result = run(["bash", "-c", f"source {ROOT / 'scripts' / 'env.sh'} && echo $ROS_DOMAIN_ID"], tmp_path, env)
    if valid:
        assert (result.returncode, result.stdout, result.stderr) == (0, f"{value or 42}\n", ""), result
    else:
        assert result.returncode == 2 and result.stdout == "", result
        assert re.fullmatch(r"led_ros: LED_ROS_DOMAIN_ID=.+ is not a ROS domain id: use an integer from 0 to 101\n",
                            result.stderr), result.stderr
