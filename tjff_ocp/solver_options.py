"""Solver options checked against the solvers' own option lists, before any work starts.

IPOPT's options (name, type, range, allowed strings) are a table generated from IPOPT's own option
documentation (``print_options_documentation``) of the installed IPOPT and shipped as
``tjff_ocp/data/ipopt_options.json``; regenerate it with ``python3 -m tjff_ocp.solver_options``
after an IPOPT upgrade. FATROP's option names are asked of FATROP itself (a one-variable problem
solved with the options: FATROP refuses an unknown name), its values must be numbers, integers
(``max_iter``, ``print_level``) or strings.

Errors are plain ``ValueError`` messages (``unknown IPOPT option 'max_itr'; nearest: max_iter``), so
a pydantic validator of the maneuver file turns them into ``file:line: solver.ipopt: ...``.
"""
from __future__ import annotations

import difflib
import html
import json
import math
import re
import subprocess
import sys
from functools import lru_cache
from importlib import resources
from typing import Any

__all__ = ["check_ipopt_options", "check_fatrop_options", "ipopt_table", "generate_ipopt_table"]

_TABLE = "ipopt_options.json"
#: FATROP options that take integers (all others numbers or strings).
_FATROP_INT = {"max_iter", "print_level", "acceptable_iter", "max_watchdog_steps", "max_soc"}


@lru_cache(maxsize=1)
def ipopt_table() -> dict[str, dict[str, Any]]:
    """``{name: {"type": "real"|"integer"|"string", "lower", "upper", "lower_strict", "upper_strict",
    "values"}}`` of every IPOPT option (the shipped table)."""
    text = resources.files("tjff_ocp.data").joinpath(_TABLE).read_text()
    return json.loads(text)["options"]


def _nearest(name: str, names: list[str]) -> str:
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
    return f"; nearest: {close[0]}" if close else ""


def _fmt(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _numeric_text(value: Any, integer: bool) -> Any:
    """``"1e-6"`` (YAML 1.1 reads exponents without a dot as text) as the number it means."""
    if not isinstance(value, str):
        return value
    try:
        v = float(value)
    except ValueError:
        return value
    if integer and v.is_integer():
        return int(v)
    return v


def check_ipopt_options(options: dict[str, Any]) -> dict[str, Any]:
    """Check names, types and ranges of IPOPT options; returns them with numbers written as text
    (``tol: 1e-6``) converted.

    Raises
    ------
    ValueError
        naming the first bad option and what it expects.
    """
    table = ipopt_table()
    options = {k: (_numeric_text(v, table[k]["type"] == "integer") if k in table and table[k]["type"] != "string"
                   else v) for k, v in options.items()}
    for name, value in options.items():
        spec = table.get(name)
        if spec is None:
            raise ValueError(f"unknown IPOPT option {name!r}{_nearest(name, list(table))}")
        kind = spec["type"]
        if kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"IPOPT option {name!r} takes a string (got {_fmt(value)})")
            allowed = spec.get("values") or []
            if allowed and "*" not in allowed and value not in allowed:
                raise ValueError(f"IPOPT option {name!r}: expected one of {', '.join(allowed)} (got {_fmt(value)})")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"IPOPT option {name!r} takes {'an integer' if kind == 'integer' else 'a number'} "
                             f"(got {_fmt(value)})")
        if kind == "integer" and not (isinstance(value, int) or float(value).is_integer()):
            raise ValueError(f"IPOPT option {name!r} takes an integer (got {_fmt(value)})")
        v = float(value)
        if math.isnan(v):
            raise ValueError(f"IPOPT option {name!r} must be a number (got nan)")
        lo, hi = spec.get("lower"), spec.get("upper")
        if lo is not None and (v < lo or (spec.get("lower_strict") and v == lo)):
            raise ValueError(f"IPOPT option {name!r} must be {'>' if spec.get('lower_strict') else '>='} {lo:g} "
                             f"(got {_fmt(value)})")
        if hi is not None and (v > hi or (spec.get("upper_strict") and v == hi)):
            raise ValueError(f"IPOPT option {name!r} must be {'<' if spec.get('upper_strict') else '<='} {hi:g} "
                             f"(got {_fmt(value)})")
    return options


def check_fatrop_options(options: dict[str, Any]) -> dict[str, Any]:
    """Check FATROP option values' types, then ask FATROP whether it knows every name; returns the
    options with numbers written as text converted.

    Raises
    ------
    ValueError
        naming the first bad option.
    """
    options = {k: _numeric_text(v, k in _FATROP_INT) for k, v in options.items()}
    if "layout" in options:  # the engine's stage layout (tjff_ocp.ocp.stagewise.LAYOUTS), not FATROP's
        layout = options.pop("layout")
        if layout not in ("stagewise", "condensed"):
            raise ValueError(f"FATROP option 'layout' must be stagewise or condensed (got {_fmt(layout)})")
        return dict(check_fatrop_options(options), layout=layout) if options else {"layout": layout}
    for name, value in options.items():
        if name in _FATROP_INT and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"FATROP option {name!r} takes an integer (got {_fmt(value)})")
        if isinstance(value, float) and not math.isfinite(value) and name not in ("max_wall_time",):
            raise ValueError(f"FATROP option {name!r} must be finite (got {value})")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value < 0 and name != "print_level":
            raise ValueError(f"FATROP option {name!r} must be >= 0 (got {_fmt(value)})")
    unknown = _fatrop_unknown(tuple(sorted((k, type(v).__name__) for k, v in options.items())), options)
    if unknown:
        raise ValueError(f"unknown FATROP option {unknown!r}")
    return options


def _fatrop_unknown(_key: tuple, options: dict[str, Any]) -> str | None:
    """The first option name FATROP refuses on a one-variable problem, or None."""
    import casadi as ca  # only when FATROP options are given

    x = ca.SX.sym("x")
    probe = {k: v for k, v in options.items()}
    probe.update({"max_iter": 1, "print_level": 0})
    try:
        s = ca.nlpsol("fatrop_option_probe", "fatrop", {"x": x, "f": x ** 2},
                      {"fatrop": probe, "structure_detection": "none", "print_time": False})
        s(x0=1.0)
    except RuntimeError as exc:
        m = re.search(r"option not supported: (\S+)", str(exc))
        if m:
            return m.group(1)
        return None  # a failure for another reason is the solve's business
    return None


# ------------------------------------------------------------------------------------------------
# generating the table from IPOPT's own documentation
# ------------------------------------------------------------------------------------------------
_PROBE = """
import casadi as ca
x = ca.SX.sym("x")
s = ca.nlpsol("s", "ipopt", {"x": x, "f": x ** 2}, {"ipopt.print_options_documentation": "yes",
              "ipopt.print_options_mode": "doxygen", "ipopt.print_advanced_options": "yes",
              "ipopt.max_iter": 0, "print_time": False})
s(x0=1)
"""


def _number(text: str) -> float:
    text = html.unescape(text).strip()
    m = re.fullmatch(r"10<sup>([+-]?\d+)</sup>", text)
    if m:
        return 10.0 ** int(m.group(1))
    return float(text.replace("+inf", "inf"))


def generate_ipopt_table() -> dict[str, Any]:
    """Run the installed IPOPT's option documentation and parse it into the table format."""
    doc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120).stdout
    options: dict[str, dict[str, Any]] = {}
    for block in doc.split("\\anchor OPT_")[1:]:
        m = re.match(r"(\w+)\s*\n<strong>(\w+)</strong>", block)
        if not m:
            continue
        name = m.group(2)
        body = html.unescape(block)
        kind_m = re.search(r"this (real|integer|string) option", body)
        if not kind_m:
            continue
        entry: dict[str, Any] = {"type": kind_m.group(1)}
        if entry["type"] == "string":
            vals = re.findall(r"^ - ([^:\s]+):", body, flags=re.M)
            entry["values"] = vals
        else:
            rng = re.search(r"valid range for this \w+ option is (.*?) and its default", body, flags=re.S)
            text = rng.group(1) if rng else "unrestricted"
            parts = re.split(r"\s*(<|≤)\s*", text.replace("&le;", "≤"))
            # forms: "lo < name", "lo ≤ name ≤ hi", "name < hi", "unrestricted"
            if name in parts:
                i = parts.index(name)
                if i >= 2:
                    entry["lower"] = _number(parts[i - 2])
                    entry["lower_strict"] = parts[i - 1] == "<"
                if i + 2 < len(parts):
                    entry["upper"] = _number(parts[i + 2])
                    entry["upper_strict"] = parts[i + 1] == "<"
        options[name] = entry
    return {"source": "IPOPT print_options_documentation (doxygen mode, advanced options), via casadi",
            "options": options}


if __name__ == "__main__":
    from pathlib import Path

    table = generate_ipopt_table()
    target = Path(__file__).resolve().parent / "data" / _TABLE
    target.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(table['options'])} IPOPT options to {target}")
