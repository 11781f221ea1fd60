"""The wall clock of a command, counted from the start of the process.

A command's reported wall time must match what ``/usr/bin/time`` measures: the interpreter's start,
the imports and the symbolic build come before any timer in our code could start. On Linux the
process's start is read from ``/proc/self/stat`` (clock ticks since boot, 10 ms resolution) and
compared with ``CLOCK_BOOTTIME``; elsewhere the clock starts when this module is first imported
(which ``tjff_ocp.cli`` does first of all).

>>> from tjff_ocp.clock import elapsed
>>> 0.0 <= elapsed() < 3600.0
True
"""
from __future__ import annotations

import os
import time

__all__ = ["process_start", "command_start", "elapsed"]

_IMPORTED = time.perf_counter()


def _process_age() -> float | None:
    """Seconds since this process started, from ``/proc`` (``None`` where that is not available)."""
    try:
        with open("/proc/self/stat", "rb") as fh:
            fields = fh.read().rsplit(b")", 1)[1].split()
        start_ticks = int(fields[19])  # field 22 of proc(5); the list starts at field 3 (state)
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return age if 0.0 <= age < 365 * 86400.0 else None


def _start() -> float:
    age = _process_age()
    now = time.perf_counter()
    if age is None:
        return _IMPORTED
    return min(now - age, _IMPORTED)


_START = _start()


def process_start() -> float:
    """The ``time.perf_counter()`` value at the start of this process (or of the first import of
    this module where the process's start cannot be read)."""
    return _START


#: seconds from the process's start within which a command counts as the process's own (``python3 -m
#: tjff_ocp.cli ...``: the interpreter's start and the CLI's light imports take 0.1-2 s)
FRESH_S = 5.0


def command_start(entry: float) -> float:
    """The ``time.perf_counter()`` value at which the running command started: the process's start
    when the command was entered (at ``entry``) within :data:`FRESH_S` of it (a fresh ``tjff-ocp``
    process: start-up and imports count), else ``entry`` itself (a command run inside a long-lived
    process: a test, a notebook, a script calling :func:`tjff_ocp.cli.main`)."""
    return _START if entry - _START <= FRESH_S else float(entry)


def elapsed() -> float:
    """Wall seconds since the start of this process."""
    return time.perf_counter() - _START
