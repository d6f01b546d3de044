"""Errors that reach the user as one line and exit status 2."""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(Exception):
    """Bad input from the user: a flag, a config file or a controller file.

    The command line prints ``led-ros: error: <message>`` and exits with status 2, without a
    traceback and before anything on disk is changed.
    """
