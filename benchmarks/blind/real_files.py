"""The public real files of ``../shared/real`` through the commands a new user runs (issue 12).

Each command runs as ``python3 -m tjff_ocp.cli ...`` (the code of this checkout, as the console script
would with ``PYTHONPATH`` set); its exit code, its last line on stderr (the one-line reason of a refusal),
the last lines on stdout and its CPU time (user + system of the child) are written to ``OUT.json`` and a
table to ``OUT.md``. Nothing is judged here: the table is read against ``docs/identification.md`` ("Real
files"), where every run must end with a clear outcome.

Run::

    python3 -m benchmarks.blind.real_files --out benchmarks/results/blind/NAME   # OUT.json, OUT.md
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

REAL = "../shared/real"
X500 = "problems/vehicles/quadrotor_x500.yaml"
#: The air-flight declarations of docs/real_logs.md ("Identify").
AIR = ["--fixed-tilt-deg", "0", "--omega-max", "1000", "--surface-z", "100", "--segments", "armed"]
RAW = ["--channels", "phi,theta,psi,p,q,r,ax,ay,az,z"]

#: (name, command after ``tjff-ocp``, what a new user is doing); ``{out}`` is the run's output folder.
RUNS: tuple[tuple[str, list[str], str], ...] = (
    ("ulg_naive", ["identify", f"{REAL}/robologs_test.ulg", "--out", "{out}"], "first try, no options"),
    ("robologs_inspect", ["inspect", f"{REAL}/robologs_test.ulg"], "what the log holds"),
    ("robologs_declared", ["identify", f"{REAL}/robologs_test.ulg", "--fixed-tilt-deg", "0", "--omega-max", "1000",
                           "--surface-z", "100", "--out", "{out}"], "the three declarations the refusal asks for"),
    ("robologs_free", ["identify", f"{REAL}/robologs_test.ulg", "--vehicle", X500, *AIR, "--fit", "Kt_air,Kq_air",
                       *RAW, "--out", "{out}", "--time-budget", "300"], "docs/real_logs.md, default acceptance"),
    ("robologs_kstep", ["identify", f"{REAL}/robologs_test.ulg", "--vehicle", X500, *AIR, "--fit", "Kt_air,Kq_air",
                        *RAW, "--acceptance", "kstep", "--out", "{out}", "--time-budget", "300"],
     "docs/real_logs.md, as the refusal says"),
    ("robologs_eval", ["evaluate", f"{REAL}/robologs_test.ulg", "--vehicle", X500, *AIR, *RAW, "--out", "{out}"],
     "how far the nominal model is"),
    ("sample_inspect", ["inspect", f"{REAL}/sample_log_small.ulg"], "what the log holds"),
    ("sample_free", ["identify", f"{REAL}/sample_log_small.ulg", "--vehicle", X500, *AIR, "--fit", "Kt_air,Kq_air",
                     *RAW, "--out", "{out}", "--time-budget", "300"], "docs/real_logs.md, default acceptance"),
    ("sample_kstep", ["identify", f"{REAL}/sample_log_small.ulg", "--vehicle", X500, *AIR, "--fit", "Kt_air,Kq_air",
                      *RAW, "--acceptance", "kstep", "--out", "{out}", "--time-budget", "300"],
     "docs/real_logs.md, as the refusal says"),
    ("bin_inspect", ["inspect", f"{REAL}/small.BIN"], "what the log holds"),
    ("bin_naive", ["identify", f"{REAL}/small.BIN", "--out", "{out}"], "first try, no options"),
    ("bin_declared", ["identify", f"{REAL}/small.BIN", "--fixed-tilt-deg", "0", "--omega-max", "1000",
                      "--out", "{out}", "--time-budget", "300"], "the two declarations the refusal asks for"),
    ("bin_table", ["identify", f"{REAL}/small.BIN", "--topic-map", "{rovmap}", "--out", "{out}", "--time-budget", "300"],
     "as the refusal says: a table with zero speed at 1500 us (the shipped DataFlash map + rotor_speed, tilt)"),
    ("bin_table_raw", ["identify", f"{REAL}/small.BIN", "--topic-map", "{rovmap}", "--channels",
                       "z,phi,theta,psi,u,v,w,p,q,r,ax,ay,az", "--out", "{out}", "--time-budget", "300"],
     "the same without the constant position (as the refusal says)"),
    ("bin_table_quiet", ["identify", f"{REAL}/small.BIN", "--topic-map", "{rovmap}", "--channels",
                         "z,psi,u,v,w,p,q,r,ax,ay,az", "--out", "{out}", "--time-budget", "300"],
     "the channels the refusal leaves (no position, no quantized roll and pitch)"),
    ("bin_armed", ["identify", f"{REAL}/small.BIN", "--fixed-tilt-deg", "0", "--omega-max", "1000",
                   "--segments", "armed", "--out", "{out}", "--time-budget", "300"], "only the armed part"),
    ("bin_eval", ["evaluate", f"{REAL}/small.BIN", "--vehicle", "problems/vehicles/tjff.yaml", "--fixed-tilt-deg", "0",
                  "--omega-max", "1000", "--out", "{out}"], "the nominal model on it"),
    ("rcbench_identify", ["identify", f"{REAL}/rcbench_T7056_2019-11-05.csv", "--out", "{out}"], "the wrong command"),
    ("rcbench_no_medium", ["fit-thruster", f"{REAL}/rcbench_T7056_2019-11-05.csv", "--out", "{out}"],
     "the stand fit, medium forgotten"),
    ("rcbench_fit_thruster", ["fit-thruster", f"{REAL}/rcbench_T7056_2019-11-05.csv", "--medium", "air",
                              "--out", "{out}"], "the stand fit"),
    ("ulg_fit_thruster", ["fit-thruster", f"{REAL}/robologs_test.ulg", "--medium", "air", "--out", "{out}"],
     "a flight log to the stand fit"),
)


def run(name: str, argv: list[str], root: Path) -> dict:
    """One command: exit code, last stderr line, the tail of stdout, CPU and wall time."""
    out = root / name
    rovmap = root / "rov_map.yaml"
    if not rovmap.exists():
        root.mkdir(parents=True, exist_ok=True)
        shipped = Path(__file__).resolve().parents[2] / "tjff_ocp" / "data" / "topicmaps" / "dataflash.yaml"
        rovmap.write_text(shipped.read_text() + "rotor_speed: {table: {command: [1100, 1500, 1900], omega: [-50, 0, 50]}}\n"
                          "fixed_tilt_deg: [0, 0, 0, 0]\n")
    cmd = [sys.executable, "-m", "tjff_ocp.cli"] + [a.replace("{out}", str(out)).replace("{rovmap}", str(rovmap))
                                                    for a in argv]
    if "--out" in argv:
        cmd.append("--force")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    last = next((ln for ln in reversed(err) if "error:" in ln), err[-1] if err else "")
    return {"name": name, "command": "tjff-ocp " + " ".join(argv).replace("{out}", f"out/real/{name}").replace("{rovmap}", "rov_map.yaml"),
            "exit_code": p.returncode, "error_line": last if p.returncode else "",
            "stdout_tail": p.stdout.splitlines()[-12:],
            "cpu_s": round((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), 2), "wall_s": round(wall, 1)}


def main(argv: list[str] | None = None) -> int:
    """Run :data:`RUNS` (or ``--only`` of them) and write ``OUT.json`` and ``OUT.md``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="results path without suffix (OUT.json, OUT.md)")
    ap.add_argument("--work", default="out/real", help="output folders of the commands")
    ap.add_argument("--only", default="", help="comma-separated run names")
    a = ap.parse_args(argv)
    keep = set(filter(None, a.only.split(",")))
    rows = []
    for name, cmd, why in RUNS:
        if keep and name not in keep:
            continue
        row = run(name, cmd, Path(a.work))
        row["what"] = why
        rows.append(row)
        print(f"{name}: exit {row['exit_code']} ({row['cpu_s']} s CPU) {row['error_line'][:160]}", flush=True)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    out.with_suffix(".json").write_text(json.dumps({"code": commit, "runs": rows}, indent=1) + "\n")
    lines = [f"# Real files through the CLI ({commit})", "", "| run | what | command | exit | one-line outcome | CPU s |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        outcome = r["error_line"] or (r["stdout_tail"][-1] if r["stdout_tail"] else "")
        lines.append(f"| {r['name']} | {r['what']} | `{r['command']}` | {r['exit_code']} | {outcome.replace('|', '/')} "
                     f"| {r['cpu_s']} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
