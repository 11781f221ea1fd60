"""Physical and practical ranges of the numbers a user gives, stated once.

Command-line options (``argtype``) and file schemas (``check``) use these ranges, so a duration of
``-5``, ``nan`` or ``1e9`` s, a rate of 0 Hz, a seed of -1 or a sample time of 1e-9 s is refused
before any work starts, naming the option or key and the range.

A run's memory is bounded by :data:`MEMORY_BUDGET_BYTES`: a record or simulation grid of more than
:func:`max_samples` samples (at :data:`BYTES_PER_SAMPLE`) is refused with the numbers.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

__all__ = ["Limit", "LIMITS", "MEMORY_BUDGET_BYTES", "BYTES_PER_SAMPLE", "max_samples", "check", "argtype",
           "check_samples"]

#: Memory a run may allocate for its time series [bytes] (1 GiB).
MEMORY_BUDGET_BYTES = 1 << 30
#: Bytes one sample of a record or simulation costs: about 60 signals (states, inputs, outputs,
#: their copies while integrating and fitting) of 8-byte floats, times 2 for working copies.
BYTES_PER_SAMPLE = 60 * 8 * 2


def max_samples() -> int:
    """Most samples a time series may have within :data:`MEMORY_BUDGET_BYTES`."""
    return MEMORY_BUDGET_BYTES // BYTES_PER_SAMPLE


@dataclass(frozen=True)
class Limit:
    """A closed or half-open range ``[lo, hi]`` of a quantity with its unit.

    ``lo_open`` makes the lower end exclusive (``> lo``); ``integer`` requires a whole number.
    """

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        """``> 0 and <= 3600 s`` style text."""
        lo = f"{'>' if self.lo_open else '>='} {self.lo:g}"
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer " if self.integer else "a finite number "
        return f"{kind}{lo} and <= {self.hi:g}{unit}"

    def ok(self, value: float) -> bool:
        """Whether ``value`` is in the range (and finite)."""
        if isinstance(value, bool):
            return False
        v = float(value)
        if not math.isfinite(v):
            return False
        if self.integer and not float(v).is_integer():
            return False
        low_ok = v > self.lo if self.lo_open else v >= self.lo
        return low_ok and v <= self.hi


#: The ranges, by what they measure.
LIMITS: dict[str, Limit] = {
    "duration": Limit(0.0, 3600.0, "s", lo_open=True),          # one run: at most an hour
    "sample_time": Limit(1e-4, 10.0, "s"),                      # 10 kHz .. 0.1 Hz
    "rate": Limit(0.1, 10000.0, "Hz"),                          # sample rates of records
    "fit_rate": Limit(0.5, 1000.0, "Hz"),                       # rate data are decimated to for a fit
    "horizon": Limit(0.0, 60.0, "s", lo_open=True),             # k-step prediction horizon
    "seed": Limit(0, 2**32 - 1, "", integer=True),              # numpy's SeedSequence range
    "noise_scale": Limit(0.0, 100.0, "x nominal"),
    "holdout": Limit(0.0, 0.9, "", lo_open=False),              # held-out fraction of a record
    "max_effects": Limit(0, 20, "", integer=True),
    "mass": Limit(0.01, 1000.0, "kg"),                          # a vehicle, not a dust grain
    "omega": Limit(0.0, 5000.0, "rad/s"),                       # rotor speed (the shipped gears: < 700)
    "time_budget": Limit(0.0, 7 * 24 * 3600.0, "s", lo_open=True),
}


def check(name: str, value: float, limit: Limit | str) -> str | None:
    """The problem with ``value`` as a ``what was expected (got ...)`` text, or None if it fits."""
    lim = LIMITS[limit] if isinstance(limit, str) else limit
    if lim.ok(value):
        return None
    return f"{name} must be {lim.describe()} (got {value!r})"


def check_samples(n: float, what: str) -> str | None:
    """The problem with a time series of ``n`` samples (memory budget), or None."""
    cap = max_samples()
    if not math.isfinite(n) or n > cap:
        return (f"{what} would need {n:.4g} samples ({n * BYTES_PER_SAMPLE / 2**30:.3g} GiB); the memory budget "
                f"is {MEMORY_BUDGET_BYTES / 2**30:g} GiB = {cap} samples")
    return None


def argtype(limit: str):  # type: ignore[no-untyped-def]
    """An argparse ``type=`` that parses a number and checks it against ``LIMITS[limit]``."""
    lim = LIMITS[limit]

    def parse(text: str) -> float | int:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {lim.describe()} (got {text!r})") from None
        if not lim.ok(v):
            raise argparse.ArgumentTypeError(f"expected {lim.describe()} (got {text})")
        return int(v) if lim.integer else v

    parse.__name__ = limit
    return parse
