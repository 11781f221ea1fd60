"""Compiled shooting intervals (tjff_ocp.ident.ccode): the same numbers as the SX virtual machine."""
import numpy as np
import pytest

from tjff_ocp.ident import ccode
from tjff_ocp.ident import fit as fitmod
from tjff_ocp.ident.data import decimate
from tjff_ocp.ident.fit import DiscreteModel, fit_output_error
from tjff_ocp.ident.pipeline import split_segments
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TJFF_OCP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("TJFF_IDENT_COMPILE", "1")
    monkeypatch.setattr(ccode, "_FAILED", [False])
    monkeypatch.setattr(ccode, "_LOADED", {})


def _record(rate, q, effects):
    r = synthesize(SynthConfig(duration=3.0, rate=rate, effects=effects, sensors="imu_depth", seed=5))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    return (decimate(r.data, q) if q > 1 else r.data), sig


@pytest.mark.parametrize("rate,q", [(100.0, 4), (20.0, 1)])      # RK3 native substeps / RK4 steps
def test_compiled_intervals_equal_the_virtual_machine(model, rate, q):
    data, _ = _record(rate, q, {"current": DEFAULT_VALUES["current"]})
    p_base = model.p_nominal.copy()
    p_base[model.param_names.index("dL_yaw")] *= 2.0                 # a fixed value off nominal (an input "hp")
    dm = DiscreteModel(model, data.dt, data.output_names, ("Kt_water", "dL_heave", "vc_n"), p_base,
                       substeps=data.input_substeps)
    dirs = tuple(int(i) for i in np.nonzero(~dm.fixed_mask(data))[0])
    n = 5
    dm.interval_functions(3, dirs, 1, 1)                              # below the threshold: the SX functions
    sx = {k: v for k, v in dm._int_fns[(3, dirs)].items() if k in ("G", "G0", "T", "T0", "Gc")}
    th1 = dm.theta(model.p_nominal) * 1.3
    Ua, Uha = dm.model_inputs(data)[:, 5:40], dm.output_inputs(data)[:, 5:40]
    Xs = dm.simulate(dm.data_states(data)[:, 5], Ua, th1)
    lin_sx = dm.jacobians(Xs, Ua, th1, Uh=Uha, with_u=False)
    cc = dm._compiled_intervals(3, dirs, dm._int_fns[(3, dirs)])
    # the per-sample step and output Jacobians now compiled too: the same numbers
    assert "step" in dm._cc_tried and not dm._jac_fns["step"].is_a("SXFunction")
    for a, b in zip(dm.jacobians(Xs, Ua, th1, Uh=Uha, with_u=False), lin_sx):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * (1 + np.abs(b).max()))
    rng = np.random.default_rng(3)
    X0 = dm.data_states(data)[:, 10:10 + 3 * n:3].copy()
    X0[[model.index(s) for s in ("u", "v", "w", "p", "q", "r")]] += rng.normal(0, 0.2, (6, n))
    starts = range(10, 10 + 3 * n, 3)
    U = np.hstack([dm.model_inputs(data)[:, s:s + 3] for s in starts])
    Uh = np.hstack([dm.output_inputs(data)[:, s:s + 3] for s in starts])
    Y = np.hstack([data.outputs[:, s:s + 3] for s in starts])
    th = np.tile(th1[:, None], (1, n))
    for name in cc:
        if name.startswith("T"):
            args = (X0, Uh[:, :n], Y[:, :n], th)
        else:
            args = (X0, U, Uh, Y, th)
        a = [np.array(v) for v in cc[name].map(n).call(list(args))]
        b = [np.array(v) for v in sx[name].map(n).call(list(args))]
        for va, vb in zip(a, b):
            assert va.shape == vb.shape
            assert np.all(np.isfinite(va))
            np.testing.assert_allclose(va, vb, rtol=1e-13, atol=1e-13 * (1 + np.abs(vb).max()))


def test_fit_with_compiled_intervals_equals_the_virtual_machine(model, monkeypatch):
    data, sig = _record(100.0, 4, {"rotor_lag": (0.08,)})
    train, _ = split_segments(data.n, 0.3)
    free = ("Kt_water", "dL_heave", "dL_yaw")
    monkeypatch.setattr(fitmod, "COMPILE_MIN_INTERVALS", 1)
    fitmod._DM_CACHE.clear()
    monkeypatch.setenv("TJFF_IDENT_COMPILE", "0")
    a = fit_output_error(model, data, free, model.p_nominal, train, sig)
    fitmod._DM_CACHE.clear()
    monkeypatch.setenv("TJFF_IDENT_COMPILE", "1")
    b = fit_output_error(model, data, free, model.p_nominal, train, sig)
    dm = fitmod.discrete_model(model, data.dt, data.output_names, free, model.p_nominal, data.input_substeps)
    assert any(f.get("cc") for f in dm._int_fns.values())            # the second fit ran compiled
    assert a.success and b.success and a.iterations == b.iterations
    np.testing.assert_allclose(b.estimate, a.estimate, rtol=1e-9)
    assert abs(a.cost - b.cost) <= 1e-9 * a.cost
    np.testing.assert_allclose(b.ci_high, a.ci_high, rtol=1e-7)
    fitmod._DM_CACHE.clear()


def test_missing_compiler_leaves_the_virtual_machine(model, monkeypatch, capsys):
    data, sig = _record(20.0, 1, {})
    monkeypatch.setenv("CC", "/nonexistent/cc")
    dm = DiscreteModel(model, data.dt, data.output_names, ("Kt_water",))
    dirs = tuple(int(i) for i in np.nonzero(~dm.fixed_mask(data))[0])
    dm.interval_functions(3, dirs, 1, 1)
    assert dm._compiled_intervals(3, dirs, dm._int_fns[(3, dirs)]) is None
    assert "virtual machine" in capsys.readouterr().err
    assert not ccode.enabled()                      # not retried in this process
    fns = dm.interval_functions(3, dirs, 80, 1)     # a long fit still gets (SX) functions
    assert "G" in fns and not dm._int_fns[(3, dirs)]["cc"]


@pytest.mark.parametrize("rate,q", [(100.0, 4), (20.0, 1)])
def test_varying_kstep_compiled_and_batched_equals_the_virtual_machine_to_the_bit(model, rate, q):
    """The varying-current test's k-step predictions (tjff_ocp.ident.varying._kstep): every parameter vector in one
    mapped call of the compiled step, on two threads, against one virtual-machine call per vector: equal to the bit
    (the compiled step is the same SX function generated as C, its folded constants printed exactly)."""
    from tjff_ocp.ident import varying
    data, _ = _record(rate, q, {"current": DEFAULT_VALUES["current"]})
    free = ("vc_n", "vc_e", "Kt_water", "dL_yaw")
    dm = DiscreteModel(model, data.dt, data.output_names, free, model.p_nominal * 1.01, substeps=data.input_substeps)
    X0 = dm.data_states(data)
    U, Uh = dm.model_inputs(data), dm.output_inputs(data)
    th0 = dm.theta(model.p_nominal)
    ths = [th0] + [th0 + 1e-2 * np.eye(len(free))[j] for j in range(len(free))]
    got = varying._kstep(dm, X0, U, Uh, 5, ths, varying._step_function(dm))
    assert not dm._varying_F.is_a("SXFunction")                     # it ran compiled
    for th, y in zip(ths, got):
        Xk = X0[:, :data.n - 5]
        for j in range(5):
            Xk = np.array(dm.F.map(data.n - 5)(Xk, U[:, j:data.n - 5 + j], np.tile(th[:, None], (1, data.n - 5))))
        ref = dm.outputs(Xk, Uh[:, 5:], th)
        assert np.all(np.isfinite(ref)) and np.array_equal(y, ref)
    assert not np.array_equal(got[0], got[1])                         # the directions do differ


def test_compile_start_runs_beside_the_caller_and_loads_the_cache(model):
    """compile_start returns at once with the compiler running; result() loads it; a second start of the same
    source finds the library in the cache (no compiler)."""
    data, _ = _record(20.0, 1, {})
    dm = DiscreteModel(model, data.dt, data.output_names, ("Kt_water",))
    job = ccode.compile_start({"kst_F": dm.F})
    assert job._proc is not None                                     # the compiler runs as its own process
    lib = job.result()
    assert lib is not None and job.result() is lib
    ccode._LOADED.clear()
    again = ccode.compile_start({"kst_F": dm.F})
    assert again._proc is None                                       # found on disk
    x, u = dm.data_states(data)[:, 3], dm.model_inputs(data)[:, 3]
    th = dm.theta(model.p_nominal)
    assert np.array_equal(np.array(again.result()["kst_F"](x, u, th)), np.array(dm.F(x, u, th)))


def test_np_call_equals_the_ordinary_call_to_the_bit(model):
    """fit.np_call (results written by CasADi into numpy arrays) against np.array of the ordinary call's DMs: the
    same numbers and C order, on the virtual machine, mapped on threads, compiled, with empty inputs and outputs;
    broadcast inputs (a column for a mapped matrix) take the ordinary call."""
    from tjff_ocp.ident.fit import _mapped, np_call
    data, _ = _record(20.0, 1, {})
    dm = DiscreteModel(model, data.dt, data.output_names, ("Kt_water", "dL_yaw"), model.p_nominal)
    X, U, Uh = dm.data_states(data), dm.model_inputs(data), dm.output_inputs(data)
    n = X.shape[1]
    P = np.tile(dm.theta(model.p_nominal)[:, None], (1, n))
    cc = ccode.compile_functions({"npc_F": dm.F})
    empty = DiscreteModel(model, data.dt, data.output_names, (), model.p_nominal)
    cases = [(dm.F.map(n), (X, U, P)), (_mapped(dm.F, n), (X, U, P)), (_mapped(cc["npc_F"], n), (X, U, P)),
             (_mapped(dm.h, n), (X, Uh, P)), (_mapped(dm._jac("step"), n), (X, U, P)),
             (empty.F.map(n), (X, U, np.zeros((0, n)))), (dm.F, (X[:, 0], U[:, 0], P[:, 0])),
             (dm.F.map(n), (X, U, P[:, :1]))]                         # the last: broadcast, the ordinary call
    for fn, args in cases:
        got = np_call(fn, *args)
        res = fn(*args)
        ref = [np.array(v) for v in (res if isinstance(res, tuple) else (res,))]
        assert len(got) == len(ref)
        for a, b in zip(got, ref):
            assert a.shape == b.shape and a.flags["C_CONTIGUOUS"] and np.array_equal(a, b)
    assert np.any(np_call(_mapped(dm.F, n), X, U, P)[0] != X)


def test_a_dropped_compile_still_finishes_its_library(model):
    """A compile whose caller fails before result() (the varying test's smoother raising) is finished when the
    handle is dropped: the library is in the cache and no claim is left for a later process to wait on."""
    import gc
    data, _ = _record(20.0, 1, {})
    dm = DiscreteModel(model, data.dt, data.output_names, ("dL_yaw",))
    job = ccode.compile_start({"drop_F": dm.F})
    assert job._proc is not None
    so, lock = job._so, job._dir / f"{job._key}.lock"
    del job
    gc.collect()
    assert so.is_file() and not lock.exists()
