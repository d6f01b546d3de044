"""Shared start-up of the led_ros nodes: loopback default, ``--help``, the Jazzy spin pattern.

Every executable's ``main(args=None)`` calls ``run``:

* **Loopback by default.**  If neither ``ROS_AUTOMATIC_DISCOVERY_RANGE`` nor the older
  ``ROS_LOCALHOST_ONLY`` is set, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is set for this
  process before ``rclpy.init``, so a simulation never talks to other machines by accident.  Set
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` to reach other hosts.
* **Arguments.**  ``--ros-args ...`` goes to rclpy; anything else is parsed by argparse, so
  ``--help`` prints the node's parameters and exits 0 and an unknown argument exits 2.
* **Spin.**  ``rclpy.init``; build the node; ``rclpy.spin``; Ctrl-C (SIGINT) or an external
  shutdown ends the spin; the node is destroyed and rclpy shut down.  A ``UsageError`` raised
  while the node is built (a bad controller file, say) is logged as one line, and the process
  exits 2.
* **Exit.**  Run as a program (``main()`` with ``args`` None, as the console scripts call it), the
  process then ends with ``os._exit`` once stdout and stderr are flushed.  Everything that matters
  is done by then (node destroyed, rclpy and its logging shut down, DDS context released); what is
  skipped is the interpreter's own teardown, which takes 0.3-0.6 s here (numba/llvmlite, pymunk,
  the DDS libraries) and would make several nodes stopped at once by SIGINT miss a 2 s budget on a
  loaded machine.  Called with explicit ``args`` (tests, embedding), ``run`` just returns.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Sequence

__all__ = ["apply_loopback_default", "non_ros_args", "run"]


def apply_loopback_default(environ: dict | None = None) -> None:
    """Default DDS discovery to this machine unless the user chose a range."""
    env = os.environ if environ is None else environ
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env and "ROS_LOCALHOST_ONLY" not in env:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def non_ros_args(argv: Sequence[str], prog: str) -> list[str]:
    """The arguments outside ``--ros-args ... --`` (program name first); bad ROS arguments (a params
    file that is missing or not valid YAML, a malformed ``-p``) end the program with one line and
    status 2."""
    from rclpy.utilities import remove_ros_args

    try:
        return remove_ros_args(args=list(argv))
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError
        # "Failed to parse ROS arguments: ... Error: <reason>, at <C source>, at ...": the reason.
        text = " ".join(str(exc).split(", at /")[0].split())
        print(f"{prog}: error: {text}", file=sys.stderr)
        raise SystemExit(2) from None


def run(make_node: Callable[[], object], args: Sequence[str] | None, *, prog: str, description: str,
        parameters: str) -> int:
    """Parse arguments, spin the node ``make_node()`` builds until shutdown; the exit status."""
    argv = list(sys.argv if args is None else args)
    apply_loopback_default()
    import rclpy
    from rclpy.executors import ExternalShutdownException

    parser = argparse.ArgumentParser(
        prog=prog, description=description, epilog=parameters,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{prog} [-h] [--ros-args [-p NAME:=VALUE] [-r FROM:=TO] ...]")
    parser.parse_args(non_ros_args(argv, prog)[1:])

    from led_ros.errors import UsageError

    rclpy.init(args=argv)
    node = None
    status = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except UsageError as exc:
        rclpy.logging.get_logger(prog).error(str(exc))
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return finish(status, args)


def finish(status: int, args: Sequence[str] | None) -> int:
    """End a node's ``main``: as a program (``args`` None), exit now (see Exit above); else return."""
    if args is None:
        import rclpy

        rclpy.get_default_context().destroy()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status
