"""The issue-16 fuzz corpus: case preparation, and a runner that counts outcomes by kind.

The cases are in ``tests/cli/corpus/cases.yaml`` (format described there). ``tests/cli/test_corpus.py``
runs each in-process through :func:`tjff_ocp.cli.main`. Run as a script, this module runs every case
as a subprocess of ``python3 -m tjff_ocp.cli`` against a checkout (default: this one) and prints the
counts by outcome, as in the issue's table::

    python3 tests/cli/cli_corpus.py                      # this checkout
    python3 tests/cli/cli_corpus.py --against /work/main # another checkout (its tjff_ocp first on the path)
    python3 tests/cli/cli_corpus.py --in-process         # in one process (fast; also with --against)
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]
CORPUS = Path(__file__).resolve().parent / "corpus"
PROBLEMS = ROOT / "problems"
REAL = ROOT.parent / "shared" / "real"
SENTINEL = "the user's own file: must survive\n"


def load_cases() -> list[dict[str, Any]]:
    """The corpus cases (plain YAML written by us, read with the safe loader)."""
    return yaml.safe_load((CORPUS / "cases.yaml").read_text())


def _patched_vehicle(patch: dict[str, Any], path: Path) -> Path:
    data = yaml.safe_load((PROBLEMS / "vehicles" / "tjff.yaml").read_text())
    for key, value in patch.items():
        cur = data
        *parents, last = key.split(".")
        for k in parents:
            cur = cur[k]
        cur[last] = value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    # the shipped vehicle refers to data tables by relative path: keep them reachable
    for extra in (PROBLEMS / "vehicles").iterdir():
        if extra.name != "tjff.yaml" and not (path.parent / extra.name).exists():
            if extra.is_file():
                shutil.copy(extra, path.parent / extra.name)
    return path


def _data_csv(mutation: str, path: Path) -> Path:
    """A 50 Hz, 12 s identification record with varied inputs, then one unit mistake."""
    n = 600
    t = np.arange(n) * 0.02
    rng = np.random.default_rng(16)
    cols: dict[str, tuple[str, np.ndarray]] = {"t": ("s", t)}
    for i, c in enumerate(("x", "y", "z")):
        cols[c] = ("m", 0.1 * np.sin(0.3 * t + i) + (1.0 if c == "z" else 0.0) + 1e-3 * rng.standard_normal(n))
    for i, c in enumerate(("phi", "theta", "psi")):
        cols[c] = ("rad", 0.05 * np.sin(0.7 * t + i) + 1e-3 * rng.standard_normal(n))
    for i, c in enumerate(("u", "v", "w")):
        cols[c] = ("m/s", 0.05 * np.cos(0.3 * t + i) + 1e-3 * rng.standard_normal(n))
    for i, c in enumerate(("p", "q", "r")):
        cols[c] = ("rad/s", 0.03 * np.cos(0.7 * t + i) + 1e-3 * rng.standard_normal(n))
    for i in range(4):
        cols[f"omega_{i + 1}"] = ("rad/s", 30 + 10 * np.sin(1.1 * t + i))  # the water gear: 10 .. 50 rad/s
        cols[f"beta_{i + 1}"] = ("rad", 0.1 * np.sin(0.9 * t + i))
    if mutation == "rpm":
        for i in range(4):
            cols[f"omega_{i + 1}"] = ("rad/s", cols[f"omega_{i + 1}"][1] * 60 / (2 * np.pi))  # rpm
    elif mutation == "ms":
        cols["t"] = ("s", t * 1000)  # 20 "seconds" per sample
    elif mutation == "slow_clock":
        cols["t"] = ("s", np.arange(n) * 1.0)  # a 1 kHz log in ms: 1 "second" per sample
    elif mutation == "stuck_z":
        cols["z"] = ("m", np.full(n, 1.0))
    elif mutation == "backwards":
        tb = t.copy()
        tb[300:] -= 3.0
        cols["t"] = ("s", tb)
    elif mutation == "degrees":
        cols["phi"] = ("rad", np.rad2deg(cols["phi"][1]) * 20)
    names = list(cols)
    lines = [",".join(f"{c} [{cols[c][0]}]" for c in names)]
    for k in range(n):
        cells = [f"{cols[c][1][k]:.9g}" for c in names]
        if mutation == "nan" and k == 100:
            cells[names.index("phi")] = "nan"
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def _bench_csv(mutation: str, path: Path) -> Path:
    n = 400
    t = np.arange(n) * 0.01
    omega = 100 + 50 * (np.arange(n) // 100)
    thrust = 1e-4 * omega ** 2
    torque = 1e-6 * omega ** 2
    rows = ["t [s],omega [rad/s],thrust [N],torque [N m]"]
    for k in range(n):
        tk = t[k] - (2.0 if mutation == "backwards" and k >= 200 else 0.0)
        th = "nan" if mutation == "nan" and k == 50 else f"{thrust[k]:.6g}"
        rows.append(f"{tk:.6g},{omega[k]:.6g},{th},{torque[k]:.6g}")
    path.write_text("\n".join(rows) + "\n")
    return path


def _warm(kind: str, path: Path) -> Path:
    if kind == "one_phase":
        shutil.copy(CORPUS / "warm_one_phase.npz", path)
    elif kind == "missing_array":
        d = np.load(CORPUS / "warm_one_phase.npz", allow_pickle=False)
        meta = json.loads(str(d["meta"]))
        np.savez(path, meta=np.array(json.dumps(meta)), p0_x=d["p0_x"])
    return path


def prepare(case: dict[str, Any], tmp: Path) -> list[str]:
    """Create the case's files in ``tmp`` and return its argv (placeholders filled in)."""
    tmp.mkdir(parents=True, exist_ok=True)
    subst = {"{C}": str(CORPUS), "{P}": str(PROBLEMS), "{T}": str(tmp), "{R}": str(REAL)}
    if "vehicle_patch" in case:
        subst["{V}"] = str(_patched_vehicle(case["vehicle_patch"], tmp / "vehicle.yaml"))
    if "data" in case:
        subst["{D}"] = str(_data_csv(case["data"], tmp / "data.csv"))
    if "bench" in case:
        subst["{B}"] = str(_bench_csv(case["bench"], tmp / "bench.csv"))
    if "warm" in case:
        _warm(case["warm"], tmp / "w.npz")
    for src, dst in (case.get("copy_corpus") or {}).items():
        shutil.copy(CORPUS / src, tmp / dst)
    for src, dst in (case.get("copy_real") or {}).items():
        shutil.copy(REAL / src, tmp / dst)
        subst["{R}"] = str(tmp)
    for rel in case.get("user_files", []):
        p = tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(SENTINEL)
    argv = []
    for a in case["argv"]:
        a = str(a)
        for k, v in subst.items():
            a = a.replace(k, v)
        argv.append(a)
    return argv


def user_files_intact(case: dict[str, Any], tmp: Path) -> bool:
    """Whether every user file of the case still holds its content."""
    return all((tmp / rel).is_file() and (tmp / rel).read_text() == SENTINEL for rel in case.get("user_files", []))


def one_error_line(lines: list[str]) -> bool:
    """Whether the error is one line, the last: at most two progress lines come before it, and no
    other line looks like an error or a traceback."""
    if not lines or len(lines) > 3:
        return False
    others = lines[:-1]
    return not any(("error" in ln.lower() or "traceback" in ln.lower() or ln.startswith(" ")) for ln in others)


def judge(case: dict[str, Any], code: int | None, stderr: str, tmp: Path) -> str:
    """Outcome kind of one run (the issue's table)."""
    if not user_files_intact(case, tmp):
        return "user files overwritten"
    if code is None:
        return "hang (killed)"
    if "Traceback (most recent call last)" in stderr or "internal error" in stderr:
        return "Python traceback"
    if code == 0:
        return "bad input accepted, exit 0"
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else ""
    named = all(n.lower() in last.lower() for n in case.get("names", []))
    leaked = any(f in stderr for f in case.get("forbid", []))
    if code == case["exit"] and one_error_line(lines) and named and not leaked:
        return "one-line error naming file/key"
    return "error missing file/key, not one line, or misleading"


class _CaseTimeout(BaseException):
    """The per-case alarm of the in-process runner."""


def _in_process(argv: list[str], cwd: Path, timeout: float) -> tuple[int | None, str]:
    """Run ``tjff_ocp.cli.main`` (of the checkout first on ``sys.path``) in this process.

    Returns (exit code, stderr); the code is None if the case ran past ``timeout`` (a hang). An
    exception escaping ``main`` is reported as the traceback the console script would print.
    """
    import contextlib
    import io
    import signal
    import traceback

    from tjff_ocp.cli import main

    def alarm(signum, frame):  # type: ignore[no-untyped-def]
        raise _CaseTimeout()

    err, out = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    code: int | None
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except _CaseTimeout:
                code = None
            except BaseException:  # noqa: BLE001 - what the console script would print
                err.write(traceback.format_exc())
                code = 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(old)
    return code, err.getvalue()


def _run_all(against: Path, timeout: float, in_process: bool = False, start: int = 0, stop: int | None = None,
             ids: tuple[str, ...] = ()) -> None:
    import tempfile

    env = dict(os.environ, PYTHONPATH=str(against), MPLBACKEND="Agg")
    counts: dict[str, list[str]] = {}
    cases = [c for c in load_cases() if not (c.get("needs_real") and not REAL.is_dir())][start:stop]
    if ids:
        cases = [c for c in cases if c["id"] in ids]
    t0 = time.time()
    with tempfile.TemporaryDirectory() as td:
        for case in cases:
            tmp = Path(td) / case["id"]
            argv = prepare(case, tmp)
            if in_process:
                code, err = _in_process(argv, tmp, timeout)
            else:
                try:
                    p = subprocess.run([sys.executable, "-m", "tjff_ocp.cli", *argv], capture_output=True, text=True,
                                       timeout=timeout, env=env, cwd=tmp)
                    code, err = p.returncode, p.stderr
                except subprocess.TimeoutExpired as exc:
                    code = None
                    err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            kind = judge(case, code, err, tmp)
            counts.setdefault(kind, []).append(case["id"])
            last = (err.strip().splitlines() or [""])[-1][:150]
            print(f"{case['id']:38s} {kind:28s} rc={code} | {last}", flush=True)
    how = "in-process" if in_process else f"subprocesses, timeout {timeout:g} s"
    print(f"\n{len(cases)} cases against {against} in {time.time() - t0:.0f} s ({how})\n")
    print("| outcome | count |\n|---|---|")
    for kind, ids in sorted(counts.items(), key=lambda kv: -len(kv[1])):
        print(f"| {kind} | {len(ids)} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", default=str(ROOT), help="checkout whose tjff_ocp to run (default: this one)")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds before a case counts as a hang")
    ap.add_argument("--in-process", action="store_true",
                    help="call the checkout's tjff_ocp.cli.main in this process (fast: imports paid once; a case "
                         "past --timeout counts as a hang)")
    ap.add_argument("--start", type=int, default=0, help="first case (index) to run, to split a slow run")
    ap.add_argument("--stop", type=int, default=None, help="run cases before this index only")
    ap.add_argument("--ids", default="", help="comma-separated case ids to run (default: all)")
    a = ap.parse_args()
    if a.in_process:  # the checkout's tjff_ocp first on the path, imported once for every case
        sys.path.insert(0, str(Path(a.against).resolve()))
        os.environ["MPLBACKEND"] = "Agg"
    _run_all(Path(a.against), a.timeout, a.in_process, a.start, a.stop, tuple(i for i in a.ids.split(",") if i))
