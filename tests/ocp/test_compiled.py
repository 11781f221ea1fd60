"""Compiled block functions (tjff_ocp.ocp.compiled): the same numbers as the SX virtual machine, cached
on disk, reused by a later transcription, and a safe fallback when compiling is not possible."""
from __future__ import annotations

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
                    ("", "auto"), ("bogus", "auto")):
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
