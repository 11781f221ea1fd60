"""Typed errors of tjff-ocp.

Every error a user can cause (a bad file, infeasible request, failed solve) is a subclass of
:class:`TjffError`; the command-line interface prints ``str(err)`` as one line and exits non-zero,
without a traceback.
"""
from __future__ import annotations


class TjffError(Exception):
    """Base class of all errors raised by tjff-ocp for user-facing problems.

    ``exit_code`` is what the command line returns for it: 2 for bad input (the default), 1 for a
    run that was set up correctly but did not succeed (:class:`SolveError`, :class:`SimulationError`,
    :class:`BudgetExceeded`).
    """

    exit_code: int = 2


class InputFileError(TjffError):
    """A user-written file (YAML, CSV, ULog) is malformed or violates its schema.

    Parameters
    ----------
    path
        The file.
    message
        What is wrong and what was expected.
    key
        Dotted key path (YAML) or column name (CSV), if known.
    line
        1-based line number (YAML) or row number (CSV), if known.
    """

    def __init__(self, path: str, message: str, key: str | None = None, line: int | None = None):
        self.path = _printable(str(path))
        self.key = None if key is None else _printable(str(key))
        self.line = line
        self.message = _printable(str(message))
        where = self.path if line is None else f"{self.path}:{line}"
        text = f"{where}: {self.key}: {self.message}" if self.key else f"{where}: {self.message}"
        super().__init__(text)


def _printable(text: str) -> str:
    """One line: control characters (a newline in a key, a NUL in a path) as escapes."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class ParameterFileError(InputFileError):
    """The vehicle parameter file is invalid."""


class SpecError(InputFileError):
    """A problem/maneuver/controller specification file is invalid."""


class DataError(InputFileError):
    """Measured or bench data is unusable (NaN, non-monotonic time, missing columns, ...)."""


class ModelError(TjffError):
    """A model cannot be built from the given parameters or options."""


class SimulationError(TjffError):
    """A simulation failed (integrator error, non-finite state)."""

    exit_code = 1


class SolveError(TjffError):
    """An optimization (optimal control, trim, fit) did not succeed."""

    exit_code = 1


class TrimError(SolveError):
    """No equilibrium exists (or none was found) for the requested condition."""


class UsageError(TjffError):
    """A command-line argument is invalid (out of its range, not finite, inconsistent).

    Parameters
    ----------
    option
        The option, e.g. ``--duration``.
    message
        What was expected, ending with ``(got ...)``.
    """

    def __init__(self, option: str, message: str):
        self.option = option
        self.message = message
        super().__init__(f"{option}: {message}")


class OutputExistsError(TjffError):
    """The output folder holds files a run would replace (and ``--force`` was not given), or the
    output path cannot be a folder (it is a file, or lies below a file)."""


class BudgetExceeded(TjffError):
    """The wall-clock budget (``--time-budget``) ran out before the run finished."""

    exit_code = 1
