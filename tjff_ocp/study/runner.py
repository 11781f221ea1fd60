"""Run a study's cases on a local process pool (default), in this process (``workers=1``) or on an
existing Dask distributed cluster, writing each row as it finishes.

The pool is :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method (safe
with CasADi and threads); the cluster is reached through ``dask.distributed.Client.submit``.
Both run the same function, :func:`tjff_ocp.study.cases.evaluate_case`, on a self-contained payload.
At most as many cases are in flight as there are workers, so a case can start from the solution of
its nearest already-solved neighbour (continuation; base kind ``solve``).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from tjff_ocp.errors import SpecError, TjffError
from tjff_ocp.study.results import RESULTS_PARQUET, ResultsTable, read_rows, summarize
from tjff_ocp.study.sampling import Case, make_cases, neighbour_order, scaled_points
from tjff_ocp.study.spec import OUTPUTS, Study

__all__ = ["RunReport", "run_study", "Progress", "columns_of", "cluster_address"]


@dataclass
class RunReport:
    """What a run did: the cases it ran (ids, in finishing order), those it skipped as done, where."""

    out: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    backend: str = ""
    workers: int = 0
    wall_time: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def columns_of(study: Study) -> list[tuple[str, str]]:
    """The results table's columns (name, unit): ids, parameters, status and bookkeeping, outputs."""
    from tjff_ocp.study.results import META_COLUMNS

    cols = [("case_id", ""), ("case_index", "")]
    cols += [(p.column, study.units.get(p.column, "")) for p in study.parameters]
    cols += list(META_COLUMNS)
    units = OUTPUTS[study.kind]
    for name in study.spec.outputs:
        last = name.rsplit(".", 1)[-1]
        unit = units.get(name, "s" if last.endswith("_s") else "m" if last.endswith("_m") else "")
        cols.append((name, unit))
    return cols


def cluster_address(text: str) -> str:
    """``dask://HOST:PORT`` -> ``tcp://HOST:PORT`` (other Dask schemes pass through)."""
    text = text.strip()
    if text.startswith("dask://"):
        return "tcp://" + text[len("dask://"):]
    if "://" not in text:
        return "tcp://" + text
    return text


def _fmt(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Progress:
    """One status line on stderr: done / failed / running, elapsed and ETA.

    On a terminal the line is redrawn in place; otherwise one line is printed per finished case.
    """

    def __init__(self, name: str, total: int, done_before: int, stream: TextIO | None = sys.stderr):
        self.name, self.total, self.before = name, total, done_before
        self.stream = stream
        self.t0 = time.perf_counter()
        self.done = self.failed = self.running = 0
        self.tty = bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())

    def line(self, last: str = "") -> str:
        el = time.perf_counter() - self.t0
        finished = self.done
        left = self.total - self.before - finished
        eta = el / finished * left if finished else float("nan")
        text = (f"study {self.name}: {self.before + finished}/{self.total} done ({self.failed} failed), "
                f"{self.running} running, elapsed {_fmt(el)}, ETA {_fmt(eta) if left else '0s'}")
        return text + (f" | {last}" if last else "")

    def show(self, last: str = "") -> None:
        if self.stream is None:
            return
        if self.tty:
            cols = 120
            self.stream.write("\r" + self.line(last)[:cols].ljust(cols))
        else:
            self.stream.write(self.line(last) + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------------------------------------
# backends: the same submit / wait / result on a local pool, in-process, or a Dask cluster
# ------------------------------------------------------------------------------------------------
class _Serial:
    name = "serial"

    def __init__(self) -> None:
        self.slots = 1

    def submit(self, fn, payload):
        from concurrent.futures import Future

        f: Future = Future()
        try:
            f.set_result(fn(payload))
        except BaseException as exc:  # noqa: BLE001
            f.set_exception(exc)
        return f

    def wait(self, futures, timeout):
        return [f for f in futures if f.done()]

    def close(self, wait: bool = True) -> None:
        pass


class _Pool:
    name = "local pool"

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self._new()

    def _new(self) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.ex = ProcessPoolExecutor(max_workers=self.slots, mp_context=mp.get_context("spawn"))

    def submit(self, fn, payload):
        from concurrent.futures.process import BrokenProcessPool

        try:
            return self.ex.submit(fn, payload)
        except BrokenProcessPool:
            self.restart()
            return self.ex.submit(fn, payload)

    def restart(self) -> None:
        self.ex.shutdown(wait=False, cancel_futures=True)
        self._new()

    def wait(self, futures, timeout):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(futures, timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def close(self, wait: bool = True) -> None:
        self.ex.shutdown(wait=wait, cancel_futures=True)


class _Dask:
    name = "dask"

    def __init__(self, address: str, workers: int | None) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise TjffError("--cluster needs dask.distributed: pip install 'dask[distributed]'") from None
        self.address = cluster_address(address)
        try:
            self.client = Client(self.address, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise TjffError(f"cannot reach the Dask scheduler at {self.address}: {' '.join(str(exc).split())}") from None
        threads = sum(self.client.nthreads().values())
        self.slots = int(workers or max(threads, 1))
        self.name = f"dask {self.address} ({len(self.client.nthreads())} workers, {threads} threads)"
        self._n = 0

    def submit(self, fn, payload):
        self._n += 1
        return self.client.submit(fn, payload, pure=False, key=f"tjff-case-{payload['case_id']}-{self._n}")

    def wait(self, futures, timeout):
        from distributed import wait

        try:
            wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass
        except Exception:  # noqa: BLE001 - dask's own TimeoutError type differs between versions
            pass
        return [f for f in futures if f.done()]

    def close(self, wait: bool = True) -> None:
        self.client.close()


# ------------------------------------------------------------------------------------------------
def _payload_base(study: Study) -> dict[str, Any]:
    tracking = (study.spec.tracking.model_dump() if study.spec.tracking is not None else
                {"omega_margin": 0.85, "points_per_interval": 4, "max_position_error": 0.1, "open_loop": True})
    return {"kind": study.kind, "outputs": list(study.spec.outputs), "base_name": study.base_path.name,
            "vehicle_name": study.vehicle_path.name, "tracking": tracking,
            "cold_retry": study.spec.continuation.cold_retry,
            "return_solution": study.kind == "solve" and study.spec.continuation.enabled}


def run_study(study: Study, out: str | Path, *, workers: int | None = None, cluster: str | None = None,
              resume: bool = False, continuation: bool | None = None, stream: TextIO | None = sys.stderr,
              plots: bool = True, poll: float = 1.0) -> RunReport:
    """Run every case of a study not yet in ``out`` and write the table, summary and plots.

    Parameters
    ----------
    study
        From :func:`tjff_ocp.study.load_study`.
    out
        Output directory (results.parquet, results.csv, summary.json, study.json, plots).
    workers
        Local pool size (default: the study's ``workers`` or the machine's cores); 1 runs the cases
        in this process. With a cluster: the number of cases in flight (default: its threads).
    cluster
        ``dask://HOST:PORT`` of an existing Dask scheduler (default: the study's ``cluster`` block;
        none: the local pool).
    resume
        Continue a study in ``out``: the cases already in its table are skipped. Without it an
        existing table is an error (nothing is overwritten).
    continuation
        Override ``continuation.enabled`` of the study (warm start from the nearest solved neighbour).
    stream
        Where progress goes (None: silent).

    Returns
    -------
    RunReport
    """
    from tjff_ocp.results import write_json
    from tjff_ocp.study.cases import evaluate_case, plan_reference

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SpecError(str(out), "--out must be a directory (a file of that name exists; not overwriting it)")
    done_rows = read_rows(out) if resume else []
    if not resume and (out / RESULTS_PARQUET).exists():
        raise SpecError(str(out), f"already holds a study's results ({RESULTS_PARQUET}); pass --resume to continue "
                                  "it, or choose another --out (nothing is overwritten)")
    cases = make_cases(study)
    columns = columns_of(study)
    if done_rows:
        have = set(done_rows[0])
        missing = [n for n, _ in columns if n not in have]
        if missing:
            raise SpecError(str(out / RESULTS_PARQUET), f"--resume: the table has no column {missing[0]!r}; it was "
                                                        "written by a different study (use another --out)")
    table = ResultsTable(out, columns, done_rows, metadata={"study": study.spec.name, "kind": study.kind})
    done = table.done_ids
    todo = [c for c in cases if c.case_id not in done]
    report = RunReport(out=out, skipped=[c.case_id for c in cases if c.case_id in done])
    cont = study.spec.continuation.enabled if continuation is None else bool(continuation)
    cont = cont and study.kind == "solve"
    cols = [p.column for p in study.parameters]
    pts_all = scaled_points(cases, cols) if cases else np.zeros((0, len(cols)))
    point = {c.case_id: pts_all[i] for i, c in enumerate(cases)}
    if cont and todo:
        order = neighbour_order(np.array([point[c.case_id] for c in todo]))
        todo = [todo[i] for i in order]
    write_json(out / "study.json", {"name": study.spec.name, "study_file": str(study.path),
                                    "base_spec": str(study.base_path), "vehicle": str(study.vehicle_path),
                                    "spec": study.spec.model_dump(mode="json"),
                                    "cases": [{"case_id": c.case_id, "case_index": c.index, **c.values}
                                              for c in cases]})
    address = cluster or (study.spec.cluster.address if study.spec.cluster is not None else None)
    n_local = workers or study.spec.workers or os.cpu_count() or 1
    if address:
        backend: Any = _Dask(address, workers)
    elif n_local <= 1:
        backend = _Serial()
    else:
        backend = _Pool(min(n_local, max(len(todo), 1)))
    report.backend, report.workers = backend.name, backend.slots
    prog = Progress(study.spec.name, len(cases), len(cases) - len(todo), stream)
    if stream is not None:
        stream.write(f"study {study.spec.name}: {len(cases)} cases ({len(report.skipped)} already done), "
                     f"{study.kind} of {study.base_path.name}, on {backend.name} with {backend.slots} "
                     f"{'slot' if backend.slots == 1 else 'slots'}{', continuation on' if cont else ''}\n")
        stream.flush()
    base = _payload_base(study)
    plan = None
    if study.kind == "track" and todo and not any(p.key.startswith("spec.") for p in study.parameters):
        if stream is not None:
            stream.write(f"study {study.spec.name}: planning {study.base_path.name} on the nominal vehicle and "
                         "designing the TVLQR (once for every case)\n")
        plan = plan_reference(study.base_data, study.vehicle_data, base["tracking"], study.base_path.name)
    t_start = time.perf_counter()
    solved: list[tuple[np.ndarray, str, Any]] = []
    pending = list(todo)
    inflight: dict[Any, Case] = {}
    max_d = study.spec.continuation.max_distance

    def payload_of(case: Case) -> dict[str, Any]:
        b, v = study.case_inputs(case.values)
        pl = dict(base, case_id=case.case_id, base=b, vehicle=v, nominal_vehicle=study.vehicle_data, plan=plan)
        if cont and solved:
            d = [float(np.linalg.norm(p - point[case.case_id])) for p, _, _ in solved]
            k = int(np.argmin(d))
            if d[k] <= max_d:
                pl["warm"], pl["warm_start_from"] = solved[k][2], solved[k][1]
        return pl

    def finish(case: Case, result: dict[str, Any]) -> None:
        row = {"case_id": case.case_id, "case_index": case.index, **case.values, **result["row"]}
        table.add(row)
        report.ran.append(case.case_id)
        prog.done += 1
        if not row["success"]:
            prog.failed += 1
        if result.get("solution") is not None:
            solved.append((point[case.case_id], case.case_id, result["solution"]))
        prog.running = len(inflight)
        warm = f", warm from {row['warm_start_from'][:6]}" if row.get("warm_start_from") else ""
        it = f", {int(row['iterations'])} it" if row.get("iterations") is not None else ""
        wt = f" in {row['wall_time']:.1f} s" if row.get("wall_time") is not None else ""
        prog.show(f"{case.case_id[:8]} {row['status']}{wt}{it}{warm}")

    attempts: dict[str, int] = {}
    try:
        while pending or inflight:
            while pending and len(inflight) < backend.slots:
                case = pending.pop(0)
                inflight[backend.submit(evaluate_case, payload_of(case))] = case
                prog.running = len(inflight)
            for fut in backend.wait(list(inflight), poll):
                if fut not in inflight:      # moved back to pending after a pool restart
                    continue
                case = inflight.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died: retry once, then a row
                    attempts[case.case_id] = attempts.get(case.case_id, 0) + 1
                    if isinstance(backend, _Pool):
                        backend.restart()       # every case in flight died with the pool: run them again
                        for c2 in list(inflight.values()):
                            pending.insert(0, c2)
                        inflight.clear()
                    if attempts[case.case_id] <= 1:
                        pending.insert(0, case)
                        continue
                    result = {"row": {"status": "error", "success": False, "iterations": None,
                                      "reason": f"worker died: {type(exc).__name__}: "
                                                f"{' '.join(str(exc).split())}"[:400],
                                      "wall_time": None, "warm_start_from": "", "cold_retry": False, "worker": ""},
                              "solution": None}
                finish(case, result)
            prog.running = len(inflight)
    except KeyboardInterrupt:
        prog.close()
        if stream is not None:
            stream.write(f"study {study.spec.name}: interrupted; {len(table.rows)} rows kept in {out}; "
                         "continue with --resume\n")
        backend.close(wait=False)
        raise
    backend.close()
    prog.close()
    report.wall_time = time.perf_counter() - t_start
    summ = summarize(table.rows, cols, list(study.spec.outputs))
    summ.update({"name": study.spec.name, "kind": study.kind, "study_file": str(study.path),
                 "base_spec": str(study.base_path), "backend": backend.name, "slots": backend.slots,
                 "continuation": {**summ["continuation"], "enabled": cont},
                 "this_run": {"ran": len(report.ran), "skipped_as_done": len(report.skipped),
                              "wall_time_s": report.wall_time}})
    if plan is not None:
        summ["plan"] = plan["plan"]
    if not table.rows:
        table.write()
    report.files = [out / "results.parquet", out / "results.csv", write_json(out / "summary.json", summ)]
    report.summary = summ
    if plots and table.rows:
        from tjff_ocp.study.plots import plot_study

        try:
            report.files += plot_study(out, study)
        except Exception as exc:  # noqa: BLE001 - the table is written; say what went wrong with the plots
            summ["plot_error"] = f"{type(exc).__name__}: {exc}"
            write_json(out / "summary.json", summ)
            if stream is not None:
                stream.write(f"study {study.spec.name}: plots not drawn: {type(exc).__name__}: {exc}\n")
    if stream is not None:
        rate = summ["success_rate"]
        stream.write(f"study {study.spec.name}: {summ['succeeded']}/{summ['cases']} succeeded"
                     f"{f' ({100 * rate:.0f} %)' if rate is not None else ''}; by status {summ['by_status']}; "
                     f"this run {len(report.ran)} cases in {report.wall_time:.1f} s; wrote {out}/\n")
        stream.flush()
    return report
