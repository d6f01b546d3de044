"""How a command ends on bad input (one line, exit status 2) and on a stop signal (exit 130)."""

from __future__ import annotations

import errno
import signal
import threading
from contextlib import contextmanager
from typing import Any, Iterator

__all__ = ["UsageError", "errno_name", "os_error_line", "raise_interrupt", "sigterm_as_interrupt"]


class UsageError(Exception):
    """Bad input from the user: a flag, a config file or a controller file.

    The command line prints ``led-ros: error: <message>`` and exits with status 2, without a
    traceback and before anything on disk is changed.
    """


def errno_name(exc: OSError) -> str:
    """The symbolic name of an OS error's errno (ENOSPC, EACCES, ...)."""
    return errno.errorcode.get(exc.errno, str(exc.errno)) if exc.errno is not None else type(exc).__name__


def os_error_line(exc: OSError) -> str:
    """An OS error as one line: the path, what went wrong and the errno's name."""
    where = f"{exc.filename}: " if exc.filename is not None else ""
    return f"{where}{exc.strerror or exc} ({errno_name(exc)})"


def raise_interrupt(_signum: int, _frame: Any) -> None:
    """A signal handler that stops the main thread as Ctrl-C does."""
    raise KeyboardInterrupt


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt, as Ctrl-C does, while the block runs in the main thread
    (where signals arrive), so it stops the command the same way: what the block saves on
    KeyboardInterrupt (a run's checkpoint) is saved, and the command exits 130."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
