"""Result files a user can reload: CSV with units in the header, JSON summaries.

CSV header cells are ``name [unit]``; :func:`read_csv` returns the columns and their units.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["write_csv", "read_csv", "write_json", "to_jsonable"]


def write_csv(path: str | Path, columns: Mapping[str, tuple[str, Sequence[Any]]]) -> Path:
    """Write columns ``{name: (unit, values)}`` to CSV with a ``name [unit]`` header row.

    Values may be numbers or strings (e.g. a phase name); all columns must have equal length.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    data = [list(columns[n][1]) for n in names]
    lengths = {len(d) for d in data}
    if len(lengths) > 1:
        raise ValueError(f"columns of unequal length: { {n: len(d) for n, d in zip(names, data)} }")
    header = ",".join(f"{n} [{columns[n][0]}]" if columns[n][0] else n for n in names)
    rows = []
    for i in range(lengths.pop() if lengths else 0):
        cells = []
        for d in data:
            v = d[i]
            cells.append(repr(float(v)) if isinstance(v, (float, np.floating, int, np.integer)) and not isinstance(v, bool) else str(v))
        rows.append(",".join(cells))
    path.write_text(header + "\n" + "\n".join(rows) + ("\n" if rows else ""))
    return path


def read_csv(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a CSV written by :func:`write_csv`: returns ``(columns, units)``.

    Numeric columns become float arrays, others stay arrays of str.

    Raises
    ------
    tjff_ocp.errors.DataError
        if the file is missing, binary or has no header row.
    """
    from tjff_ocp.errors import DataError
    from tjff_ocp.yamlio import read_text_file

    lines = read_text_file(path, DataError, kind="CSV").splitlines()
    if not lines:
        raise DataError(str(path), "empty file; expected a header row 'name [unit],...'")
    header = lines[0].split(",")
    names, units = [], {}
    for h in header:
        h = h.strip()
        if h.endswith("]") and " [" in h:
            n, u = h[:-1].split(" [", 1)
        else:
            n, u = h, ""
        names.append(n)
        units[n] = u
    cols: dict[str, list[str]] = {n: [] for n in names}
    for ln in lines[1:]:
        if not ln.strip():
            continue
        for n, v in zip(names, ln.split(",")):
            cols[n].append(v)
    out: dict[str, np.ndarray] = {}
    for n, vals in cols.items():
        try:
            out[n] = np.array([float(v) for v in vals])
        except ValueError:
            out[n] = np.array(vals)
    return out, units


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays/scalars (and nested containers) into JSON-compatible values.

    Non-finite floats become ``None`` so the file stays strict JSON.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, data: Mapping[str, Any]) -> Path:
    """Write a JSON summary (numpy values converted, indented)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
    return path
