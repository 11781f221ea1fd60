"""Where the main job's time goes, stage by stage, in one process (issue 14, item 4; s14-main8).

Runs ``tjff-ocp solve`` (default: the README's main job, ``problems/water_exit.yaml --quiet``) in
this process with timers around its steps (every binding of each function in the package is
wrapped): CPU (``time.process_time``) and wall seconds, call counts, and the wall clock at each
call's end; the IPOPT calls per transcription size. The plot workers' CPU is the children's.

Run: ``python3 benchmarks/bench_main_job_stages.py [solve SPEC --out DIR --quiet --force ...]``.
"""
import sys, time, os, importlib, json
T0c, T0w = time.process_time(), time.perf_counter()
from tjff_ocp import cli
import tjff_ocp.clock as clock
REC = {}
TARGETS = [
 "tjff_ocp.ocp.spec:load_maneuver", "tjff_ocp.params:load_vehicle", "tjff_ocp.ocp.speccheck:check_maneuver",
 "tjff_ocp.ocp.speccheck:load_lines",
 "tjff_ocp.model:build_model", "tjff_ocp.ocp.maneuver:build_problem",
 "tjff_ocp.ocp.library:solve_with_library", "tjff_ocp.ocp.library:default_library", "tjff_ocp.ocp.library:library_presolve",
 "tjff_ocp.ocp.library:_coarse_optimum",
 "tjff_ocp.ocp.transcription:transcribe", "tjff_ocp.ocp.solve:solve",
 "tjff_ocp.ocp.verify:resimulate_phases", "tjff_ocp.ocp.presolve:predicted_meshes", "tjff_ocp.ocp.presolve:mapped_start",
 "tjff_ocp.ocp.presolve:presolve_solution",
 "tjff_ocp.ocp.solve:_phase_solutions", "tjff_ocp.ocp.verify:bound_excess", "tjff_ocp.ocp.solve:_violations",
 "tjff_ocp.ocp.output:write_outputs", "tjff_ocp.ocp.output:plot_jobs", "tjff_ocp.results:write_csv",
 "tjff_ocp.results:write_json", "tjff_ocp.ocp.solution:Solution.save", "tjff_ocp.plotting:PlotWorkers.wait",
 "tjff_ocp.plotting:PlotWorkers.__init__", "tjff_ocp.plotting:PlotWorkers.submit",
 "tjff_ocp.ocp.transcription:Transcription.solver",
]
def wrap(f, name):
    def w(*a, **k):
        c, t = time.process_time(), time.perf_counter()
        try: return f(*a, **k)
        finally:
            r = REC.setdefault(name, [0, 0.0, 0.0, []]); r[0] += 1; r[1] += time.process_time() - c; r[2] += time.perf_counter() - t
            r[3].append(round(time.perf_counter() - T0w, 3))
    w.__wrapped__ = f
    return w
for t in TARGETS:
    mod, attr = t.split(":")
    try:
        m = importlib.import_module(mod)
    except Exception as e:
        print("skip", t, e); continue
    if "." in attr:
        cls, meth = attr.split(".")
        C = getattr(m, cls, None)
        if C is None: print("skip", t); continue
        setattr(C, meth, wrap(getattr(C, meth), t)); continue
    f = getattr(m, attr, None)
    if f is None: print("skip", t); continue
    wf = wrap(f, t)
    for mm in list(sys.modules.values()):
        if mm and getattr(mm, "__name__", "").startswith("tjff_ocp"):
            for k, v in list(vars(mm).items()):
                if v is f: setattr(mm, k, wf)
# IPOPT calls
from tjff_ocp.ocp import transcription as TR
orig = TR.Transcription.solver
def solver(self, opts=None):
    s = orig(self, opts); n = self.n_w
    class W:
        def __call__(s_, **kw):
            c, t = time.process_time(), time.perf_counter()
            try: return s(**kw)
            finally:
                r = REC.setdefault(f"IPOPT n_w={n}", [0, 0.0, 0.0, []]); r[0] += 1; r[1] += time.process_time() - c; r[2] += time.perf_counter() - t
        def stats(s_): return s.stats()
    return W()
TR.Transcription.solver = solver
imp_c, imp_w = time.process_time(), time.perf_counter()
args = sys.argv[1:] or ["solve", "problems/water_exit.yaml", "--out", str(__import__("tempfile").mkdtemp(prefix="tjff-stages-")), "--quiet", "--force"]
code = cli.main(args)
endc, endw = time.process_time(), time.perf_counter()
print(f"{'stage':55s} {'n':>3s} {'cpu':>7s} {'wall':>7s}  ends")
print(f"{'imports before main (cli + patched modules)':55s} {'':3s} {imp_c:7.3f} {imp_w - T0w:7.3f}")
for k, (n, c, w, ends) in REC.items():
    print(f"{k:55s} {n:3d} {c:7.3f} {w:7.3f}  {ends[:4]}")
print(f"{'main() total':55s} {'':3s} {endc - imp_c:7.3f} {endw - imp_w:7.3f}")
print(f"{'process CPU total':55s} {'':3s} {endc:7.3f}")
import resource; ch = resource.getrusage(resource.RUSAGE_CHILDREN); print("children cpu", ch.ru_utime + ch.ru_stime)
os._exit(code)
