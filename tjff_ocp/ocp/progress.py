"""What a user sees while a maneuver solves: a one-screen progress view, and the solver's full log
in a file.

The NLP solver (IPOPT through CasADi) prints its log through Python's ``sys.stdout``. While a
solve runs, :meth:`Progress.capture` puts a :class:`Progress` in its place: every line goes to the
log file (``DIR/solver.log`` in the CLI), the raw log is echoed only when asked for (``--verbose``),
and IPOPT's iteration lines are parsed into a compact view: the stage (build, solve on which mesh,
verify, refine, outputs), the iteration, the objective, the primal and dual infeasibility, the
barrier parameter and the elapsed time. On a terminal the view is one line updated in place; on
a pipe or a file it is a line every ``interval_s`` seconds and one per finished solve.

Example
-------
>>> import io
>>> p = Progress(stream=io.StringIO(), tty=False)
>>> with p.capture():
...     print("   3  1.2500000e+00 4.00e-02 1.00e+00  -1.0 1.00e+00    -  1.00e+00 1.00e+00f  1")
>>> p.last.iteration, p.last.inf_pr
(3, 0.04)
"""
from __future__ import annotations

import contextlib
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Iterator

__all__ = ["Progress", "IterationLine", "parse_iteration"]

# IPOPT's iteration table: iter objective inf_pr inf_du lg(mu) ||d|| lg(rg) alpha_du alpha_pr ls
_NUM = r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|nan|inf)"
_ITER = re.compile(rf"^\s*(\d+)([rh]?)\s+({_NUM})\s+({_NUM})\s+({_NUM})\s+({_NUM}|-)\s+({_NUM})\s+(\S+)\s+"
                   rf"({_NUM})\s+({_NUM})[a-zA-Z]?\s+(\d+)\s*$")


@dataclass
class IterationLine:
    """One parsed line of IPOPT's iteration table."""

    iteration: int
    restoration: bool
    objective: float
    inf_pr: float
    inf_du: float
    lg_mu: float
    regularized: bool  #: lg(rg) is not '-': the inertia of the KKT matrix was corrected


def parse_iteration(line: str) -> IterationLine | None:
    """An IPOPT iteration line -> :class:`IterationLine`; any other line -> ``None``."""
    m = _ITER.match(line)
    if m is None:
        return None
    return IterationLine(iteration=int(m.group(1)), restoration=m.group(2) == "r",
                         objective=float(m.group(3)), inf_pr=float(m.group(4)), inf_du=float(m.group(5)),
                         lg_mu=float(m.group(6)) if m.group(6) != "-" else float("nan"),
                         regularized=m.group(8) != "-")


class Progress:
    """A compact progress view of a solve and a sink for the solver's log.

    Parameters
    ----------
    stream
        Where the view goes (default ``sys.stderr``).
    log_path
        A file that receives the solver's full output (IPOPT's banner, iteration table and
        statistics) and the stage lines; replaced (not appended to) by this view's first line.
    raw
        Echo the solver's raw log to ``stream`` (``--verbose``) instead of the compact view.
    compact
        Show the compact view (ignored when ``raw``). ``False`` and ``raw=False``: quiet, the log
        file is still written.
    tty
        Update one line in place; default: whether ``stream`` is a terminal.
    interval_s
        Not on a terminal: at most one iteration line per this many seconds.
    t_start
        The ``time.perf_counter()`` value the elapsed times count from (default: now; the CLI
        gives the process's start, :func:`tjff_ocp.clock.process_start`).
    """

    def __init__(self, stream: IO[str] | None = None, *, log_path: str | Path | None = None, raw: bool = False,
                 compact: bool = True, tty: bool | None = None, interval_s: float = 2.0,
                 t_start: float | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.log_path = Path(log_path) if log_path is not None else None
        self.raw = raw
        self.compact = compact and not raw
        if tty is None:
            tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.tty = tty
        self.interval_s = interval_s
        self.t_start = time.perf_counter() if t_start is None else float(t_start)
        self.stage_name = ""
        self.last: IterationLine | None = None
        self.n_iter_lines = 0
        self.n_regularized = 0
        self._log: IO[str] | None = None
        self._buf = ""
        self._last_shown = -1e9
        self._shown: IterationLine | None = None
        self._open_line = False

    # ------------------------------------------------------------------------------------------
    # what the solve loop calls
    # ------------------------------------------------------------------------------------------
    def stage(self, text: str) -> None:
        """Start a stage (e.g. ``"solve mesh 1: 30/30/30 intervals"``); shown as its own line."""
        self._end_line()
        self.stage_name = text
        self.last = None
        self.n_iter_lines = 0
        self.n_regularized = 0
        self._emit(f"[tjff-ocp {self.elapsed():6.1f} s] {text}")

    def note(self, text: str) -> None:
        """A one-line message (a finished solve, a refinement decision)."""
        self._end_line()
        self._emit(f"[tjff-ocp {self.elapsed():6.1f} s]   {text}")

    def elapsed(self) -> float:
        """Seconds since ``t_start`` (by default: since this view was created)."""
        return time.perf_counter() - self.t_start

    @contextlib.contextmanager
    def capture(self) -> Iterator["Progress"]:
        """Route ``sys.stdout`` (where CasADi prints the solver's log) through this view."""
        old = sys.stdout
        sys.stdout = self  # type: ignore[assignment]
        try:
            yield self
        finally:
            sys.stdout = old
            if self._buf:
                self._line(self._buf)
                self._buf = ""
            if self.compact and self.last is not None and self._shown is not self.last:
                self._show(force=True)  # the last iterate of this solve, if the interval hid it
            self._end_line()
            if self._log is not None:
                self._log.flush()

    def close(self) -> None:
        """End the view's line and close the log file."""
        self._end_line()
        if self._log is not None:
            self._log.close()
            self._log = None

    # ------------------------------------------------------------------------------------------
    # the text-stream protocol (sys.stdout while capturing)
    # ------------------------------------------------------------------------------------------
    def write(self, s: str) -> int:
        self._buf += s
        if "\n" in self._buf:
            *lines, self._buf = self._buf.split("\n")
            for ln in lines:
                self._line(ln)
        return len(s)

    def flush(self) -> None:
        if self._log is not None:
            self._log.flush()

    def isatty(self) -> bool:
        return False

    # ------------------------------------------------------------------------------------------
    def _line(self, ln: str) -> None:
        self._write_log(ln)
        if self.raw:
            self.stream.write(ln + "\n")
            return
        it = parse_iteration(ln)
        if it is None:
            return
        self.last = it
        self.n_iter_lines += 1
        self.n_regularized += it.regularized
        if self.compact:
            self._show()

    def _show(self, force: bool = False) -> None:
        it = self.last
        assert it is not None
        now = time.perf_counter()
        if not (force or self.tty) and now - self._last_shown < self.interval_s:
            return
        self._last_shown = now
        self._shown = it
        mu = "" if it.lg_mu != it.lg_mu else f"  lg(mu) {it.lg_mu:5.1f}"
        text = (f"[tjff-ocp {self.elapsed():6.1f} s]   it {it.iteration:4d}{'r' if it.restoration else ' '} "
                f"J {it.objective: .6e}  inf_pr {it.inf_pr:.1e}  inf_du {it.inf_du:.1e}{mu}")
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self._open_line = True
            self.stream.flush()
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def _emit(self, text: str) -> None:
        self._write_log(text)
        if self.compact or self.raw:
            self.stream.write(text + "\n")
            self.stream.flush()

    def _end_line(self) -> None:
        if self._open_line:
            self.stream.write("\n")
            self.stream.flush()
            self._open_line = False

    def _write_log(self, ln: str) -> None:
        if self.log_path is None:
            return
        if self._log is None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "w", encoding="utf-8")
        self._log.write(ln + "\n")
