"""Shared start-up of the led_ros nodes: loopback default, ``--help``, the Jazzy spin pattern.

Every executable's ``main(args=None)`` calls ``run``:

* **Loopback by default.**  If neither ``ROS_AUTOMATIC_DISCOVERY_RANGE`` nor the older
  ``ROS_LOCALHOST_ONLY`` is set, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is set for this
  process before ``rclpy.init``, so a simulation never talks to other machines by accident.  Set
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` to reach other hosts.
* **A checked domain id.**  A ``ROS_DOMAIN_ID`` outside ROS 2's safe range (``check_domain_id``)
  ends the program in ``non_ros_args``, first thing, with one line and status 2.
* **Arguments.**  ``--ros-args ...`` goes to rclpy; anything else is parsed by argparse, so
  ``--help`` prints the node's parameters and exits 0 and an unknown argument exits 2.
* **One executor** (``make_executor``): rclpy's ``EventsExecutor``, which runs each callback as
  its middleware event arrives instead of rebuilding a wait set of every entity before each one
  (the SingleThreadedExecutor spends about half of a lockstep step there).  It is still
  ``rclpy.experimental`` in Jazzy: ``LED_ROS_EXECUTOR=single-threaded`` selects the
  SingleThreadedExecutor instead, for every led_ros process.
* **Spin and stop.**  ``rclpy.init`` without rclpy's own signal handlers: SIGINT (Ctrl-C) and
  SIGTERM only set a flag (``StopRequest``), which the main loop checks between callbacks
  (``spin_until``), so no exception lands inside a callback and the context stays valid until the
  process tears it down itself.  (rclpy's handler shuts the context down at once, and a callback
  or the executor's next wait set then fails with ``RCLError: ... context is invalid``.)  A
  ``UsageError`` raised while the node is built (a bad controller file, say) is logged as one
  line, and the process exits 2.
* **Teardown with a watchdog** (``tear_down``).  rclpy is shut down, then the nodes destroyed.  If
  DDS teardown stalls (Fast DDS has been seen busy-waiting in ``destroy_participant``) for
  ``TEARDOWN_SECONDS``, the process exits anyway, with the status it was ending with: everything of
  ours is done by then.  Should the stall hold the GIL (rclpy calls into DDS without releasing it),
  Python cannot run again, and a POSIX timer ends the process a second later from a thread of its
  own, in C (``_exit_later``), after ``faulthandler`` has logged every thread's stack.
* **Exit.**  Run as a program (``main()`` with ``args`` None, as the console scripts call it), the
  process then ends with ``os._exit`` once stdout and stderr are flushed.  Everything that matters
  is done by then (node destroyed, rclpy and its logging shut down, DDS context released); what is
  skipped is the interpreter's own teardown, which takes 0.3-0.6 s here (numba/llvmlite, pymunk,
  the DDS libraries) and would make several nodes stopped at once by SIGINT miss a 2 s budget on a
  loaded machine.  Called with explicit ``args`` (tests, embedding), ``run`` just returns.
"""

from __future__ import annotations

import argparse
import faulthandler
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

__all__ = ["DOMAIN_IDS", "EXECUTORS", "ROS_PARAMETERS", "TEARDOWN_SECONDS", "StopRequest", "apply_loopback_default",
           "check_domain_id", "declare_parameters", "describe_use_sim_time", "executor_kind", "finish", "init",
           "make_executor", "non_ros_args", "run", "spin_until", "tear_down"]

ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")  # every rclpy node's own


def apply_loopback_default(environ: dict | None = None) -> None:
    """Default DDS discovery to this machine unless the user chose a range."""
    env = os.environ if environ is None else environ
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env and "ROS_LOCALHOST_ONLY" not in env:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


# ROS 2's rule (docs.ros.org, Concepts > Intermediate > "The ROS_DOMAIN_ID"): "simply choose a
# domain ID between 0 and 101, inclusive", the ids whose DDS ports are clear of the ephemeral ones
# on every platform; past 232 there is no UDP port at all.  Unchecked, rcl turned "abc" into a
# 25-line RCLError traceback, Fast DDS 300 into lines in ANSI colour, and -1 into rcl's default,
# domain 0, which other graphs share.
DOMAIN_IDS = range(0, 102)


def check_domain_id(environ: Mapping[str, str] | None = None) -> None:
    """UsageError unless ``ROS_DOMAIN_ID`` is unset, empty (rcl's default) or a decimal integer in
    DOMAIN_IDS.  Leading zeros are refused too: rcl would read 042 as octal, domain 34."""
    from led_ros.errors import UsageError, shown

    value = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "")
    if value and not (re.fullmatch(r"0|[1-9][0-9]{0,2}", value) and int(value) in DOMAIN_IDS):
        raise UsageError(f"ROS_DOMAIN_ID={shown(value)} is not a ROS domain id: use an integer from "
                         f"{DOMAIN_IDS[0]} to {DOMAIN_IDS[-1]} (LED_ROS_DOMAIN_ID for the scripts)")


EXECUTORS = ("events", "single-threaded")  # LED_ROS_EXECUTOR's values; the first is the default


def executor_kind() -> str:
    """The kind of executor ``make_executor`` makes (one of EXECUTORS); UsageError for an unknown
    ``LED_ROS_EXECUTOR``."""
    from led_ros.errors import UsageError, shown

    kind = os.environ.get("LED_ROS_EXECUTOR") or EXECUTORS[0]
    if kind not in EXECUTORS:
        raise UsageError(f"LED_ROS_EXECUTOR={shown(kind)} is not an executor; valid: {', '.join(EXECUTORS)}")
    return kind


def make_executor(context: Any = None) -> Any:
    """The executor a led_ros process spins its nodes on (see One executor above).

    UsageError for an unknown ``LED_ROS_EXECUTOR``.
    """
    if executor_kind() == "events":
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


USE_SIM_TIME = ("bool: take ROS time (now(), timers, log times) from /clock, the sim's, instead of the "
                "system clock; the messages' stamps do not depend on it")


def describe_use_sim_time(node: Any, text: str = USE_SIM_TIME) -> None:
    """Give rclpy's own ``use_sim_time`` parameter a description (rclpy declares it without one), so
    ``ros2 param describe NODE use_sim_time`` says what it does; its value is kept."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    if node.has_parameter("use_sim_time"):
        node.set_descriptor("use_sim_time", ParameterDescriptor(description=text, type=ParameterType.PARAMETER_BOOL))


def declare_parameters(node: Any, parameters: Mapping[str, tuple[Any, str]], *, read_only: Iterable[str] = (),
                       ranges: Mapping[str, Any] | None = None, refuse_unknown: bool = True,
                       use_sim_time: str = USE_SIM_TIME) -> None:
    """Declare a node's ``parameters`` {name: (default, description)}.

    Every one gets a typed default, so ``ros2 param dump`` shows them all (rclpy answers a
    get_parameters request that names an unset parameter with an empty list).  The descriptor says
    which are read-only and carries ``ranges`` {name: IntegerRange or FloatingPointRange}, which
    rclpy then enforces on every set; rclpy's ``use_sim_time`` gets the description
    ``describe_use_sim_time`` gives it.  An override for a name the node does not declare is refused
    (``refuse_unknown``): rclpy would ignore it, so a misspelt ``-p trial_sead:=3`` would silently
    run the default.  A node that shares its process with others (the learner's sim) passes False,
    since a process's ``-p`` overrides reach every node in it.
    UsageError, one line, for that, a wrong type or a value out of range.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    from led_ros.errors import UsageError, cut, shown

    read_only, ranges = set(read_only), ranges or {}
    unknown = sorted(name for name in node._parameter_overrides
                     if refuse_unknown and name not in parameters and name not in ROS_PARAMETERS
                     and not name.startswith("qos_overrides."))
    problem = (f"unknown parameter {shown(unknown[0])}; the {node.get_name()} node's parameters: "
               f"{', '.join(parameters)}") if unknown else None
    if problem is None:
        try:
            for name, (default, text) in parameters.items():
                descriptor = ParameterDescriptor(description=text, read_only=name in read_only)
                bound = ranges.get(name)
                if isinstance(bound, IntegerRange):
                    descriptor.integer_range = [bound]
                elif isinstance(bound, FloatingPointRange):
                    descriptor.floating_point_range = [bound]
                node.declare_parameter(name, default, descriptor)
            describe_use_sim_time(node, use_sim_time)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            problem = cut(" ".join(str(exc).split()), 200)  # rclpy's text holds the value given
    if problem is not None:
        # The caller never gets this half-built node to destroy, and a context torn down under a
        # live node can block: it goes now.
        node.destroy_node()
        raise UsageError(problem)


def non_ros_args(argv: Sequence[str], prog: str) -> list[str]:
    """The arguments outside ``--ros-args ... --`` (program name first).

    Every node calls it before anything else, so bad ROS input ends the program here, before
    rclpy starts or a file is written, with one line and status 2: a ROS_DOMAIN_ID outside ROS 2's
    safe range (``check_domain_id``), or bad ROS arguments (a params file that is missing or not
    valid YAML, a malformed ``-p``).
    """
    from rclpy.utilities import remove_ros_args

    from led_ros.errors import UsageError

    try:
        check_domain_id()
        return remove_ros_args(args=list(argv))
    except UsageError as exc:
        text = str(exc)
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError
        # "Failed to parse ROS arguments: ... Error: <reason>, at <C source>, at ...": the reason.
        text = " ".join(str(exc).split(", at /")[0].split())
    print(f"{prog}: error: {text}", file=sys.stderr)
    raise SystemExit(2) from None


TEARDOWN_SECONDS = 2.0  # the longest wait for DDS teardown once a node is done


class StopRequest:
    """SIGINT and SIGTERM ask the main loop to stop (install in the main thread)."""

    def __init__(self) -> None:
        self.requested = False
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    def _handle(self, _signum: int, _frame: Any) -> None:
        self.requested = True


def init(argv: Sequence[str]) -> StopRequest:
    """``rclpy.init`` with the stop flag in place of rclpy's signal handlers."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    return StopRequest()


def spin_until(executor: Any, stop: StopRequest, done: Callable[[], bool] = lambda: False,
               period: float = 0.1) -> None:
    """Spin ``executor`` until a stop is requested, ``done()``, or its context is shut down."""
    while not stop.requested and not done() and executor.context.ok():
        try:
            executor.spin_once(timeout_sec=period)
        except Exception:
            # The context shut down under the executor (rclpy.shutdown from elsewhere): a normal end.
            if executor.context.ok():
                raise
            return


def _exit_later(seconds: float, status: int) -> Callable[[], None]:
    """End the process with ``status`` in ``seconds`` unless the returned function is called first.

    The clock is a POSIX timer (``timer_create``, SIGEV_THREAD) whose expiry calls the C library's
    ``_exit(status)`` on a thread of its own: no Python runs, so a thread that holds the GIL cannot
    stop it.  Where there is no such timer, ``faulthandler``'s watchdog ends the process (status 1).
    """
    import ctypes

    class SigEvent(ctypes.Structure):  # glibc's struct sigevent (64 bytes), SIGEV_THREAD members
        _fields_ = [("value", ctypes.c_void_p), ("signo", ctypes.c_int), ("notify", ctypes.c_int),
                    ("function", ctypes.c_void_p), ("attributes", ctypes.c_void_p), ("pad", ctypes.c_int * 8)]

    class TimeSpec(ctypes.Structure):
        _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        # _exit(int) takes the timer's sigval, passed as its first argument: the status.
        exit_address = ctypes.cast(libc._exit, ctypes.c_void_p).value
        event = SigEvent(value=status, notify=2, function=exit_address)  # notify=2: SIGEV_THREAD
        timer = ctypes.c_void_p()
        if libc.timer_create(1, ctypes.byref(event), ctypes.byref(timer)) != 0:  # CLOCK_MONOTONIC
            raise OSError(ctypes.get_errno(), "timer_create")
        due = (TimeSpec * 2)(TimeSpec(0, 0), TimeSpec(int(seconds), int(seconds % 1 * 1e9)))  # no interval; due
        if libc.timer_settime(timer, 0, due, None) != 0:
            libc.timer_delete(timer)
            raise OSError(ctypes.get_errno(), "timer_settime")
    except (AttributeError, OSError):
        faulthandler.dump_traceback_later(seconds, exit=True, file=sys.stderr)
        return faulthandler.cancel_dump_traceback_later
    return lambda: libc.timer_delete(timer)


def tear_down(nodes: Sequence[Any], status: int = 0, executor: Any = None) -> bool:
    """Shut ``executor`` and rclpy down and destroy ``nodes``, at most ``TEARDOWN_SECONDS``;
    whether it finished.  The executor goes first: a node left on a live EventsExecutor stays in
    ``ros2 node list`` for 10 to 18 s after its process has gone.

    The work runs in a thread, so a stall in DDS cannot hold the process.  A stall that holds the
    GIL is logged (every thread's stack) and ends the process with ``status`` a second later (see
    Teardown above).
    """
    import rclpy

    def work() -> None:
        try:
            if executor is not None:
                executor.shutdown()
            rclpy.try_shutdown()
            for node in nodes:
                node.destroy_node()
        except Exception:  # noqa: BLE001 (an error in teardown is a teardown that is over)
            pass
        finally:
            finished.set()

    finished = threading.Event()
    sys.stdout.flush()  # nothing left in Python's buffers, should the process end from C
    sys.stderr.flush()
    faulthandler.dump_traceback_later(TEARDOWN_SECONDS + 0.5, file=sys.stderr)
    cancel_exit = _exit_later(TEARDOWN_SECONDS + 1.0, status)
    try:
        threading.Thread(target=work, name="teardown", daemon=True).start()
        return finished.wait(TEARDOWN_SECONDS)
    finally:
        cancel_exit()
        faulthandler.cancel_dump_traceback_later()


def run(make_node: Callable[[], object], args: Sequence[str] | None, *, prog: str, description: str,
        parameters: str) -> int:
    """Parse arguments, spin the node ``make_node()`` builds until shutdown; the exit status."""
    argv = list(sys.argv if args is None else args)
    apply_loopback_default()
    import rclpy

    parser = argparse.ArgumentParser(
        prog=prog, description=description, epilog=parameters,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{prog} [-h] [--ros-args [-p NAME:=VALUE] [-r FROM:=TO] ...]")
    parser.parse_args(non_ros_args(argv, prog)[1:])

    from led_ros.errors import UsageError

    stop = init(argv)
    node = executor = None
    status = 0
    try:
        executor = make_executor()  # first: a bad LED_ROS_EXECUTOR is then the only line
        node = make_node()
        executor.add_node(node)
        spin_until(executor, stop)
    except UsageError as exc:
        rclpy.logging.get_logger(prog).error(str(exc))
        status = 2
    torn_down = tear_down([node] if node is not None else [], status, executor)
    return finish(status, args, torn_down)


def finish(status: int, args: Sequence[str] | None, torn_down: bool = True) -> int:
    """End a node's ``main``: as a program (``args`` None), exit now (see Exit above); else return.

    ``torn_down`` False (a stalled teardown): exit without touching rclpy again.
    """
    if args is None:
        if torn_down:
            import rclpy

            rclpy.get_default_context().destroy()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status
