"""How a command ends on bad input (one line, exit status 2) and on a stop signal (exit 130)."""

from __future__ import annotations

import ctypes
import errno
import reprlib
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["SHOWN_CHARACTERS", "UsageError", "cut", "die_with_parent", "errno_name", "os_error_line", "raise_interrupt",
           "shown", "shown_key", "sigterm_as_interrupt"]

SHOWN_CHARACTERS = 80  # the most of a user's value a message shows


class UsageError(Exception):
    """Bad input from the user: a flag, a config file or a controller file.

    The command line prints ``led-ros: error: <message>`` and exits with status 2, without a
    traceback and before anything on disk is changed.
    """


class _ShortRepr(reprlib.Repr):
    """reprlib's bounded repr, which never builds the whole text of a big value (a YAML alias bomb
    is billions of characters), and of an integer too long to print only its size."""

    def __init__(self) -> None:
        super().__init__()
        self.maxstring = self.maxother = self.maxlong = SHOWN_CHARACTERS
        self.maxlevel = 3
        self.maxlist = self.maxtuple = self.maxdict = self.maxset = 8

    def repr_int(self, x: int, level: int) -> str:
        # Past 4 * 80 bits the digits would not fit the message anyway, and Python refuses to print
        # an int of more than 4300 digits at all (a hex literal in YAML makes one).
        if x.bit_length() > 4 * SHOWN_CHARACTERS:
            return f"<an integer of {x.bit_length()} bits>"
        return super().repr_int(x, level)


_SHORT_REPR = _ShortRepr()


def cut(text: str, limit: int = SHOWN_CHARACTERS) -> str:
    """``text`` cut to at most ``limit`` characters, "..." marking a cut."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def shown(value: object) -> str:
    """``repr(value)`` for a message, at most SHOWN_CHARACTERS long, whatever the size of ``value``."""
    return cut(_SHORT_REPR.repr(value))


def shown_key(key: object) -> str:
    """A mapping key for a message: a string as it is (``world.dt``), anything else as ``shown``."""
    return cut(key) if isinstance(key, str) else shown(key)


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


PR_SET_PDEATHSIG = 1  # prctl option, from <linux/prctl.h>


def die_with_parent() -> bool:
    """Have the kernel SIGKILL this process when the thread that started it ends, even by kill -9
    (Linux's PR_SET_PDEATHSIG; it survives exec).  Whether it could: False off Linux.

    Call it first thing in a child, or as a ``subprocess.Popen`` preexec_fn.
    """
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    return True
