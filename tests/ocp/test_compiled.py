"""Compiled block functions (tjff_ocp.ocp.compiled): the same numbers as the SX virtual machine, cached
on disk, reused by a later transcription, and a safe fallback when compiling is not possible."""
from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp import blocks, compiled
from tjff_ocp.ocp.guess import interpolated_guess

from tests.ocp.conftest import min_time_double_integrator


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty compiled-code cache in tmp_path, and no memo of this process."""
    monkeypatch.setenv("TJFF_OCP_CACHE_DIR", str(tmp_path / "cache"))

    def reset() -> None:
        blocks._COMPILED.clear()
        blocks._DERIVATIVES.clear()
        compiled._DIR.clear()
        compiled._NOTED.clear()
        compiled._MISSING.clear()
        clear_cache()

    reset()
    yield reset
    reset()


def _evaluate(tr) -> dict[str, np.ndarray]:
    w = tr.pack(interpolated_guess(tr)) + 0.01 * np.sin(np.arange(tr.n_w))
    p = tr.parameters()
    lam = np.cos(np.arange(tr.n_g))
    d = tr._derivatives
    f, grad = d["grad_f"](w, p)
    g, J = d["jac_g"](w, p)
    H = d["hess_lag"](w, p, 0.7, lam)
    return {k: np.array(ca.DM(v).nonzeros()) for k, v in
            {"f": f, "grad": grad, "g": g, "J": J, "H": H}.items()}


def test_compiled_blocks_match_the_sx_machine_and_are_reused(cache, monkeypatch):
    problem = min_time_double_integrator()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    ref = _evaluate(transcribe(problem, Radau(N=6, degree=3), cache=False))
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "1")
    tr = transcribe(problem, Radau(N=6, degree=3), cache=False)
    n_blocks = len({blocks._block_key(g.fun) for g in _groups(problem)})
    libs = sorted(compiled.cache_dir().glob("*.so"))
    assert len(libs) == n_blocks >= 3
    assert len(blocks._COMPILED) == n_blocks
    got = _evaluate(tr)
    for k in ref:  # the same operations in the same order: the same numbers to the bit
        assert ref[k].shape == got[k].shape and np.array_equal(ref[k], got[k]), k
    # a new process (no memo), default mode: loaded from disk, nothing compiled or derived
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")

    def no_compile(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("compiled again")

    monkeypatch.setattr(compiled, "compile_blocks", no_compile)
    tr2 = transcribe(problem, Radau(N=9, degree=3), cache=False)  # another mesh size: the same blocks
    assert len(blocks._COMPILED) == n_blocks and not blocks._DERIVATIVES
    sol = solve(problem, Radau(N=6, degree=3), verbose=False, cache=False)
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    sol_sx = solve(problem, Radau(N=6, degree=3), verbose=False, cache=False)
    assert sol.success and sol_sx.success
    assert sol.iterations == sol_sx.iterations and sol.objective == sol_sx.objective
    assert np.array_equal(sol.nlp["w"], sol_sx.nlp["w"])
    assert tr2.n_w > tr.n_w


def _groups(problem):  # type: ignore[no-untyped-def]
    """The block groups of the problem's transcription (SX, no compiled code)."""
    import os

    old = os.environ.get("TJFF_OCP_COMPILE")
    os.environ["TJFF_OCP_COMPILE"] = "0"
    try:
        from tjff_ocp.ocp.transcription import Transcription

        captured = []
        orig = blocks.Assembler.build

        def build(self, perm):  # type: ignore[no-untyped-def]
            captured.extend(self.groups)
            return orig(self, perm)

        blocks.Assembler.build = build
        try:
            Transcription(problem, Radau(N=3, degree=3))
        finally:
            blocks.Assembler.build = orig
        return captured
    finally:
        if old is None:
            del os.environ["TJFF_OCP_COMPILE"]
        else:
            os.environ["TJFF_OCP_COMPILE"] = old


def test_no_compiler_and_damaged_entries_fall_back_to_sx(cache, monkeypatch, capsys):
    problem = min_time_double_integrator()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    ref = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "1")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    got = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    err = capsys.readouterr().err
    assert err.count("no C compiler") == 1 and "using the SX virtual machine" in err
    assert not blocks._COMPILED
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k
    # a compiler that fails (exit status 1): noted, nothing written to the cache, SX kept
    cache()
    monkeypatch.setenv("CC", "false")
    got = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    err = capsys.readouterr().err
    assert "the C compiler failed" in err and not blocks._COMPILED
    assert not list(compiled.cache_dir().glob("*.so")) and not list(compiled.cache_dir().glob("build-*"))
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k
    # a damaged library in the cache: noted once, not used
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    d = compiled.cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    for g in _groups(problem):
        key = blocks._block_key(g.fun)
        (d / f"{key}.so").write_bytes(b"not a library")
        (d / f"{key}.json").write_text("{}")
    got = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    err = capsys.readouterr().err
    assert "not usable" in err and not blocks._COMPILED
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k


def test_mode_and_cache_folder(monkeypatch, tmp_path):
    for v, want in (("1", "compile"), ("on", "compile"), ("0", "off"), ("off", "off"), ("auto", "auto"),
                    ("", "auto"), ("bogus", "auto"), ("cached", "cached")):
        monkeypatch.setenv("TJFF_OCP_COMPILE", v)
        assert compiled.mode() == want
    compiled._DIR.clear()
    monkeypatch.delenv("TJFF_OCP_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    d = compiled.cache_dir()
    assert d.parent == tmp_path / "xdg" / "tjff-ocp" and d.name.startswith("blocks-")
    assert ca.__version__ in d.name
    compiled._DIR.clear()


def test_threaded_block_evaluation_gives_the_same_bits(cache, monkeypatch):
    """``TJFF_OCP_THREADS=2`` evaluates the large block groups on two threads: the same numbers to the
    bit as the serial maps (each instance runs the same operations), and the same solve."""
    problem = min_time_double_integrator()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    monkeypatch.setenv("TJFF_OCP_THREADS", "1")
    tr1 = transcribe(problem, Radau(N=12, degree=3), cache=False)
    ref = _evaluate(tr1)
    sol1 = solve(problem, Radau(N=12, degree=3), verbose=False, cache=False)
    monkeypatch.setenv("TJFF_OCP_THREADS", "2")
    tr2 = transcribe(problem, Radau(N=12, degree=3), cache=False)
    fun = ca.Function("sq", [ca.SX.sym("x")], [ca.SX.sym("y")], {"allow_free": True})
    assert blocks._map(fun, blocks.MIN_THREADED_INSTANCES).class_name() == "ThreadMap"
    assert blocks._map(fun, blocks.MIN_THREADED_INSTANCES - 1).class_name() == "Map"
    got = _evaluate(tr2)
    for k in ref:
        assert ref[k].shape == got[k].shape and np.array_equal(ref[k], got[k]), k
    sol2 = solve(problem, Radau(N=12, degree=3), verbose=False, cache=False)
    assert sol1.success and sol2.success and sol1.iterations == sol2.iterations
    assert np.array_equal(sol1.nlp["w"], sol2.nlp["w"])
    monkeypatch.setenv("TJFF_OCP_THREADS", "x")  # not a number: serial
    assert blocks._threads() == 1


def _wait_for(job, timeout: float = 600.0) -> None:
    import time

    t0 = time.monotonic()
    while job.exists() and time.monotonic() - t0 < timeout:
        time.sleep(0.1)
    assert not job.exists(), "the background compile did not finish"


def test_background_compile_fills_the_cache_for_the_next_run(cache, monkeypatch, tmp_path):
    """``auto`` (the default): a transcription notes the hot blocks missing from the cache,
    :func:`compiled.compile_later` compiles them in a detached process, and the next transcription
    loads them, with the SX machine's numbers (to the bit; at least to 1e-10)."""
    problem = min_time_double_integrator()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    ref = _evaluate(transcribe(problem, Radau(N=6, degree=3), cache=False))
    monkeypatch.setattr(compiled, "HOT_INSTRUCTIONS", 0)  # every block type is hot here
    monkeypatch.setattr(compiled, "BACKGROUND_NICE", 0)  # no need to yield in a test
    monkeypatch.setattr(compiled, "_lock_path", lambda: tmp_path / "lock")  # nor to wait for another compile
    compiled._MISSING.clear()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "cached")  # cached: looks up, notes nothing, starts nothing
    cache()
    transcribe(problem, Radau(N=6, degree=3), cache=False)
    assert not compiled._MISSING and compiled.compile_later() is None
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    transcribe(problem, Radau(N=6, degree=3), cache=False)
    n_blocks = len({blocks._block_key(g.fun) for g in _groups(problem)})
    assert len(compiled._MISSING) == n_blocks >= 3 and not blocks._COMPILED
    job = compiled.compile_later()
    assert job is not None and job.parent == compiled.cache_dir() and not compiled._MISSING
    _wait_for(job)
    import json

    rec = json.loads((job.parent / "last_compile.json").read_text())
    assert rec["blocks"] == rec["compiled"] == n_blocks and rec["cpu_s"] > 0
    assert len(list(job.parent.glob("*.so"))) == n_blocks
    cache()  # the next run: loads every block, derives and notes nothing
    got = _evaluate(transcribe(problem, Radau(N=8, degree=3), cache=False))
    assert len(blocks._COMPILED) == n_blocks and not blocks._DERIVATIVES and not compiled._MISSING
    assert compiled.compile_later() is None
    cache()
    got = _evaluate(transcribe(problem, Radau(N=6, degree=3), cache=False))
    for k in ref:
        assert ref[k].shape == got[k].shape and np.max(np.abs(ref[k] - got[k]), initial=0.0) <= 1e-10, k
        assert np.array_equal(ref[k], got[k]), k


def test_a_damaged_entry_is_ignored_with_a_note_and_compiled_again_in_the_background(cache, monkeypatch, capsys,
                                                                                     tmp_path):
    problem = min_time_double_integrator()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    ref = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    monkeypatch.setattr(compiled, "HOT_INSTRUCTIONS", 0)
    monkeypatch.setattr(compiled, "BACKGROUND_NICE", 0)
    monkeypatch.setattr(compiled, "_lock_path", lambda: tmp_path / "lock")
    compiled._MISSING.clear()
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    d = compiled.cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    keys = sorted({blocks._block_key(g.fun) for g in _groups(problem)})
    for key in keys:  # a truncated library and metadata that is not JSON
        (d / f"{key}.so").write_bytes(b"\x7fELF truncated")
        (d / f"{key}.json").write_text("{")
    got = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    err = capsys.readouterr().err
    assert err.count("not usable") == len(keys) and "using the SX virtual machine" in err
    assert not blocks._COMPILED and sorted(compiled._MISSING) == keys
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k
    job = compiled.compile_later()
    _wait_for(job)
    cache()
    got = _evaluate(transcribe(problem, Radau(N=5, degree=3), cache=False))
    assert sorted(blocks._COMPILED) == keys and not capsys.readouterr().err  # rebuilt, loaded, no note
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k


def test_the_cache_key_follows_the_problem_structure_not_its_numbers():
    """Durations and mesh sizes keep every block's key (one cache entry serves them all); a bound or a
    boundary value that sets a variable's scale (the scales are constants of the interval block) and
    other dynamics change the interval block's key and keep the others'."""
    from tests.ocp.conftest import OcpProblem, Duration

    def keys(problem, N=3):  # type: ignore[no-untyped-def]
        return {g.fun.name(): blocks._block_key(g.fun) for g in _groups(problem)}

    base = keys(min_time_double_integrator())
    assert len(base) >= 3
    assert keys(min_time_double_integrator(t_max=4.0)) == base  # another duration bound: the same entries
    wider = min_time_double_integrator()
    wider.phases[0].bound_input("acc", -2, 2)  # the input's scale doubles
    for other in (keys(min_time_double_integrator(distance=2.5)), keys(wider)):
        assert set(other) == set(base)
        assert [n for n in base if base[n] != other[n]] == ["interval_move_0"]

    def damped() -> OcpProblem:
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
        ocp = OcpProblem()
        ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u - 0.1 * x[1])]), ["pos", "vel"],
                           ["acc"], duration=Duration(min=0.1, max=10.0, guess=1.0), state_units=["m", "m/s"],
                           input_units=["m/s^2"])
        ph.bound_input("acc", -1, 1)
        ph.initial(pos=0, vel=0)
        ph.final(pos=1.0, vel=0)
        ocp.minimize_time()
        return ocp

    other = keys(damped())
    assert set(other) == set(base)
    changed = sorted(n for n in base if base[n] != other[n])
    assert changed and all(n.startswith("interval") for n in changed)
    assert len(changed) < len(base)


def test_the_water_exits_hot_blocks_go_to_the_background_compiler(cache, monkeypatch, capsys):
    """On the main job's problem the background job holds exactly the hot block types: the three
    phases' collocation intervals and the two hover conditions (at least HOT_INSTRUCTIONS SX
    instructions with their derivatives), largest first, each serialized to its own key; the CLI
    says so in one line. The compiler process itself is not started here."""
    import json
    from pathlib import Path

    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import cli as ocp_cli
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    root = Path(__file__).resolve().parents[2]
    spec, vehicle = load_maneuver(root / "problems" / "water_exit.yaml", [])
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    started, lowered = [], []
    monkeypatch.setattr(compiled.subprocess, "Popen",
                        lambda cmd, **kw: started.append((cmd, kw)) or SimpleNamespace(pid=4242))
    monkeypatch.setattr(compiled, "_lower_priority", lambda pid, nice: lowered.append((pid, nice)))
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    compiled._MISSING.clear()
    transcribe(built.problem, built.method, [np.full(3, 1 / 3)] * 3, cache=False)
    notes = ocp_cli._compile_later()
    assert len(started) == 1 and started[0][1]["start_new_session"] is True
    assert lowered == [(4242, 19)]  # the process and its session's autogroup, lowered by the parent at once
    job_file = Path(started[0][0][-1])
    job = json.loads(job_file.read_text())
    funs = [ca.Function.deserialize(b["fun"]) for b in job["blocks"]]
    names = [f.name() for f in funs]
    assert sorted(names) == ["bc_airborne_hover_acceleration", "bc_submerged_hover_acceleration",
                             "interval_airborne_0", "interval_breach_0", "interval_submerged_0"]
    assert names[0].startswith("interval") and names[-1].startswith("bc_")
    assert [blocks._block_key(f) for f in funs] == [b["key"] for b in job["blocks"]]
    assert job["nice"] == 19 and Path(job["folder"]) == compiled.cache_dir()
    assert len(notes) == 1 and "in the background" in notes[0]
    monkeypatch.setenv("TJFF_OCP_COMPILE", "cached")  # the suite's mode: nothing noted, nothing started
    cache()
    transcribe(built.problem, built.method, [np.full(3, 1 / 3)] * 3, cache=False)
    assert ocp_cli._compile_later() == []
    assert len(started) == 1 and not compiled._MISSING


@pytest.mark.slow
def test_the_water_exits_hot_blocks_compiled_evaluate_as_the_sx_machine(cache, monkeypatch, tmp_path):
    """The background compile's own code (run in this process) on the main job's five hot block types:
    the fine mesh's Hessian, Jacobian and gradient with them equal the SX machine's to the bit."""
    from pathlib import Path

    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    root = Path(__file__).resolve().parents[2]
    spec, vehicle = load_maneuver(root / "problems" / "water_exit.yaml", [])
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    meshes = [np.full(n, 1.0 / n) for n in (30, 40, 30)]
    monkeypatch.setenv("TJFF_OCP_COMPILE", "0")
    ref = _evaluate(transcribe(built.problem, built.method, meshes, cache=False))
    cache()
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    monkeypatch.setattr(compiled, "BACKGROUND_NICE", 0)
    monkeypatch.setattr(compiled, "_lock_path", lambda: tmp_path / "lock")
    transcribe(built.problem, built.method, [np.full(3, 1 / 3)] * 3, cache=False)
    assert len(compiled._MISSING) == 5
    popen = compiled.subprocess.Popen

    def run_here(cmd, **kw):  # type: ignore[no-untyped-def]
        if "background_main" in " ".join(cmd):  # the background process' work, here
            compiled.background_main(cmd[-1])
            return SimpleNamespace(pid=4243)
        return popen(cmd, **kw)  # the compilers

    monkeypatch.setattr(compiled.subprocess, "Popen", run_here)
    job = compiled.compile_later()
    assert not job.exists() and len(list(job.parent.glob("*.so"))) == 5
    cache()
    got = _evaluate(transcribe(built.problem, built.method, meshes, cache=False))
    assert len(blocks._COMPILED) == 5
    for k in ref:
        assert ref[k].shape == got[k].shape and np.array_equal(ref[k], got[k]), k


def test_no_more_than_max_pending_jobs_wait_for_the_background_compiler(cache, monkeypatch, tmp_path):
    """A study running ``tjff-ocp solve`` on many new structures must not queue one waiting process per
    run: with MAX_PENDING_JOBS job files in the cache folder, compile_later starts nothing."""
    problem = min_time_double_integrator()
    monkeypatch.setattr(compiled, "HOT_INSTRUCTIONS", 0)
    monkeypatch.setenv("TJFF_OCP_COMPILE", "auto")
    started = []
    monkeypatch.setattr(compiled.subprocess, "Popen", lambda *a, **k: started.append(a) or SimpleNamespace(pid=4242))
    monkeypatch.setattr(compiled, "_lower_priority", lambda pid, nice: None)
    compiled._MISSING.clear()
    cache()
    transcribe(problem, Radau(N=6, degree=3), cache=False)
    assert compiled._MISSING
    d = compiled.cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    for i in range(compiled.MAX_PENDING_JOBS):
        (d / f"job-waiting{i}.json").write_text("{}")
    assert compiled.compile_later() is None and not started
    import os

    old = compiled.STALE_JOB_S + 60.0  # a job file left by a compile that died no longer blocks
    os.utime(d / "job-waiting1.json", (os.path.getmtime(d / "job-waiting1.json") - old,) * 2)
    assert compiled._pending_jobs(d) == compiled.MAX_PENDING_JOBS - 1
    (d / "job-waiting1.json").unlink()
    (d / "job-waiting0.json").unlink()
    (d / "job-waiting0.json").write_text("{}")
    job = compiled.compile_later()
    assert job is not None and len(started) == 1 and len(list(d.glob("job-*.json"))) == compiled.MAX_PENDING_JOBS


def test_the_background_process_and_its_session_run_at_the_lowest_priority():
    """With the scheduler's autogroups a process's niceness only ranks it within its session, so the
    background compile's own session (start_new_session) gets nice 19 as well."""
    import os
    import subprocess
    from pathlib import Path

    child = subprocess.Popen(["sleep", "30"], start_new_session=True)
    try:
        compiled._lower_priority(child.pid, 19)
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == 19
        group = Path(f"/proc/{child.pid}/autogroup")
        if group.exists():  # Linux with CONFIG_SCHED_AUTOGROUP
            assert group.read_text().split()[-1] == "19"
            assert Path("/proc/self/autogroup").read_text() != group.read_text()  # not the test's own session
    finally:
        child.kill()
        child.wait()
