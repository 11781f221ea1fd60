"""The results table of a study: one row per case, written as cases finish.

``DIR/results.parquet`` (pyarrow; units in the schema metadata) and ``DIR/results.csv`` (units in
the header, ``name [unit]``, as :mod:`tjff_ocp.results`) are both rewritten atomically (temporary
file, then rename) after every finished case, so a study killed at any moment leaves a consistent
table of the cases done; ``--resume`` reads the Parquet file and skips them. ``DIR/summary.json``
holds counts by status, the success rate and quantiles of every output.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["RESULTS_PARQUET", "RESULTS_CSV", "ResultsTable", "read_results", "read_units", "summarize",
           "META_COLUMNS"]

RESULTS_PARQUET = "results.parquet"
RESULTS_CSV = "results.csv"

#: Columns every study writes besides its parameters and outputs: (name, unit).
META_COLUMNS: tuple[tuple[str, str], ...] = (
    ("status", ""), ("success", ""), ("reason", ""), ("iterations", ""), ("wall_time", "s"),
    ("warm_start_from", ""), ("cold_retry", ""), ("worker", ""))


def _replace_atomic(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


class ResultsTable:
    """The rows of a study, kept in memory and mirrored to Parquet and CSV after every row.

    Parameters
    ----------
    out : the study's output directory
    columns : ``[(name, unit), ...]`` in order (case_id and case_index first)
    rows : rows already done (from a resumed run)
    metadata : extra key -> str entries for the Parquet schema metadata (study name, ...)
    """

    def __init__(self, out: str | Path, columns: Sequence[tuple[str, str]], rows: list[dict] | None = None,
                 metadata: dict[str, str] | None = None):
        self.out = Path(out)
        self.columns = list(columns)
        self.rows: list[dict] = list(rows or [])
        self.metadata = dict(metadata or {})

    @property
    def done_ids(self) -> set[str]:
        return {str(r["case_id"]) for r in self.rows}

    def add(self, row: dict, write: bool = True) -> None:
        """Append a finished case and rewrite both files."""
        self.rows.append(row)
        if write:
            self.write()

    def _arrow(self):
        import pyarrow as pa

        arrays, fields = [], []
        for name, unit in self.columns:
            vals = [r.get(name) for r in self.rows]
            vals = [None if isinstance(v, float) and not math.isfinite(v) and not math.isinf(v) else v for v in vals]
            try:
                arr = pa.array(vals)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                arr = pa.array([None if v is None else str(v) for v in vals])
            if pa.types.is_null(arr.type):
                arr = arr.cast(pa.float64())
            elif pa.types.is_integer(arr.type) and name != "case_index":
                arr = arr.cast(pa.float64())
            arrays.append(arr)
            fields.append(pa.field(name, arr.type, metadata={"unit": unit}))
        meta = {"units": json.dumps(dict(self.columns)), **self.metadata}
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))

    def write(self) -> None:
        """Write ``results.parquet`` and ``results.csv`` (each atomically)."""
        import pyarrow.parquet as pq

        self.out.mkdir(parents=True, exist_ok=True)
        table = self._arrow()
        _replace_atomic(self.out / RESULTS_PARQUET, lambda p: pq.write_table(table, p))
        _replace_atomic(self.out / RESULTS_CSV, lambda p: p.write_text(self._csv_text()))

    def _csv_text(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([f"{n} [{u}]" if u else n for n, u in self.columns])
        for r in self.rows:
            cells = []
            for n, _ in self.columns:
                v = r.get(n)
                if v is None:
                    cells.append("")
                elif isinstance(v, bool):
                    cells.append("true" if v else "false")
                elif isinstance(v, float):
                    cells.append(repr(v))
                else:
                    cells.append(str(v))
            w.writerow(cells)
        return buf.getvalue()


def read_rows(out: str | Path) -> list[dict]:
    """The rows of ``DIR/results.parquet`` as dicts ([] if there is none)."""
    import pyarrow.parquet as pq

    path = Path(out) / RESULTS_PARQUET
    if not path.is_file():
        return []
    return pq.read_table(path).to_pylist()


def read_results(out: str | Path) -> dict[str, np.ndarray]:
    """The results table of a study directory as ``{column: numpy array}`` (numbers as float with
    NaN for missing values, flags as bool, text as str). Units: :func:`read_units`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(out) / RESULTS_PARQUET
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results table (run the study first)")
    table = pq.read_table(path)
    cols: dict[str, np.ndarray] = {}
    for name, col in zip(table.column_names, table.columns):
        vals = col.to_pylist()
        if pa.types.is_floating(col.type) or pa.types.is_integer(col.type):
            cols[name] = np.array([np.nan if v is None else v for v in vals], float)
        elif pa.types.is_boolean(col.type):
            cols[name] = np.array([bool(v) for v in vals], bool)
        else:
            cols[name] = np.array(["" if v is None else str(v) for v in vals], dtype=str)
    return cols


def read_units(out: str | Path) -> dict[str, str]:
    """The unit of every column of a study's results table."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(Path(out) / RESULTS_PARQUET).metadata or {}
    return json.loads(meta.get(b"units", b"{}"))


def _stats(values: np.ndarray) -> dict[str, Any]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"n": 0}
    q = np.quantile(v, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {"n": int(v.size), "min": float(v.min()), "q05": float(q[0]), "q25": float(q[1]), "median": float(q[2]),
            "q75": float(q[3]), "q95": float(q[4]), "max": float(v.max()), "mean": float(v.mean())}


def summarize(rows: list[dict], parameters: list[str], outputs: list[str]) -> dict[str, Any]:
    """Counts by status, success rate, per-output statistics over the successful cases, and the
    iterations and wall time of warm-started against cold cases."""
    n = len(rows)
    status: dict[str, int] = {}
    for r in rows:
        status[str(r.get("status"))] = status.get(str(r.get("status")), 0) + 1
    ok = [r for r in rows if r.get("success")]

    def col(rs: list[dict], name: str) -> np.ndarray:
        out = []
        for r in rs:
            v = r.get(name)
            out.append(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v is not None
                       else (float(v) if isinstance(v, bool) else np.nan))
        return np.array(out, float)

    stats = {name: _stats(col(ok, name)) for name in outputs + ["iterations", "wall_time"]
             if not all(isinstance(r.get(name), str) for r in ok) or not ok}
    warm = [r for r in rows if r.get("warm_start_from")]
    cold = [r for r in rows if not r.get("warm_start_from")]
    cont = {"warm_started": len(warm), "cold": len(cold),
            "warm_success_rate": (sum(bool(r.get("success")) for r in warm) / len(warm)) if warm else None,
            "cold_retries": sum(bool(r.get("cold_retry")) for r in rows),
            "median_iterations_warm": _median(col(warm, "iterations")),
            "median_iterations_cold": _median(col(cold, "iterations")),
            "median_wall_time_warm_s": _median(col(warm, "wall_time")),
            "median_wall_time_cold_s": _median(col(cold, "wall_time"))}
    fails = [{"case_id": r.get("case_id"), "status": r.get("status"), "reason": r.get("reason"),
              **{p: r.get(p) for p in parameters}} for r in rows if not r.get("success")]
    return {"cases": n, "succeeded": len(ok), "failed": n - len(ok),
            "success_rate": (len(ok) / n) if n else None, "by_status": status,
            "outputs": stats, "continuation": cont, "failures": fails[:50],
            "total_case_time_s": float(np.nansum(col(rows, "wall_time")))}


def _median(v: np.ndarray) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None
