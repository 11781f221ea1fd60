"""Output-error fit internals: the banded KKT solve, the forward-mode interval Jacobians, the cache
of discrete models, and the Gauss-Newton fit against IPOPT on the same problem."""
import numpy as np
import casadi as ca
import pytest
import scipy.sparse as sp

from tjff_ocp.ident import fit as fitmod
from tjff_ocp.ident.data import decimate
from tjff_ocp.ident.fit import _BandedKKT, _banded_solve, discrete_model, fit_output_error
from tjff_ocp.ident.pipeline import split_segments
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize


def _ms_kkt(rng, n_nodes=30, nx=4, nt=3, mu=1e-6):
    """A multiple-shooting KKT matrix [[H, Jg^T], [Jg, 0]]: node blocks, gaps x_{k+1} = A_k x_k + B_k t."""
    nw = n_nodes * nx
    H = sp.block_diag([(lambda a: a @ a.T)(rng.standard_normal((nx, nx + 2))) for _ in range(n_nodes)])
    Ht = rng.standard_normal((nw, nt)) * 0.1
    H = sp.bmat([[H, Ht], [Ht.T, np.eye(nt) * 5.0]]).tocsr()
    rows = []
    for k in range(n_nodes - 1):
        blk = np.zeros((nx, nw + nt))
        blk[:, k * nx:(k + 1) * nx] = rng.standard_normal((nx, nx))
        blk[:, (k + 1) * nx:(k + 2) * nx] = -np.eye(nx)
        blk[:, nw:] = rng.standard_normal((nx, nt))
        rows.append(blk)
    Jg = sp.csr_matrix(np.vstack(rows))
    K = sp.bmat([[H + mu * sp.eye(nw + nt), Jg.T], [Jg, None]]).tocsr()
    node = np.concatenate([np.repeat(np.arange(n_nodes), nx), np.full(nt, np.inf),
                           np.repeat(np.arange(n_nodes - 1), nx) + 0.5])
    return K, np.argsort(node, kind="stable"), nt


def test_banded_kkt_solve_equals_dense_solve(rng):
    K, order, nt = _ms_kkt(rng)
    rhs = rng.standard_normal(K.shape[0])
    ref = np.linalg.solve(K.toarray(), rhs)
    y = _banded_solve(K, rhs, order, nt)
    assert y is not None and np.allclose(y, ref, rtol=1e-9, atol=1e-10)
    band = _BandedKKT(order, nt)
    for scale in (1.0, 3.0):                        # same pattern, new values: the cached scatter is reused
        K2 = K.copy()
        K2.data = K2.data * scale
        y2 = band.solve(K2, rhs)
        assert np.allclose(y2, np.linalg.solve(K2.toarray(), rhs), rtol=1e-9, atol=1e-10)
    assert band.kl <= 12 and band.ku <= 12          # the elimination order keeps the band ~ 3 nx wide


@pytest.fixture(scope="module")
def short_record():
    r = synthesize(SynthConfig(duration=5.0, rate=20.0, effects={"current": DEFAULT_VALUES["current"]},
                               sensors="imu_depth", seed=2))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    return r.data, sig


def test_interval_jacobian_equals_symbolic_jacobian(model, short_record):
    data, _ = short_record
    dm = discrete_model(model, data.dt, data.output_names, ("Kt_water", "dL_heave"))
    dirs = (2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
    fns = dm.interval_functions(3, dirs, 1, 1)
    x = dm.data_states(data)[:, 10]
    x[[model.index(n) for n in ("u", "v", "w")]] = (0.3, -0.1, 0.05)
    U = dm.model_inputs(data)[:, 10:13]
    Y = data.outputs[:, 10:13]
    th = dm.theta(model.p_nominal)
    z, J = (np.array(v) for v in fns["G"](x, U, U, Y, th))
    assert np.all(np.isfinite(z)) and np.abs(z[:dm.nx]).max() < 1e3
    # reference: the same interval built directly, differentiated by CasADi's jacobian
    xs, ths = ca.SX.sym("x", dm.nx), ca.SX.sym("th", dm.np)
    X, es = xs, []
    for j in range(3):
        es.append(dm.h(X, U[:, j], ths) - Y[:, j])
        X = dm.F(X, U[:, j], ths)
    zr = ca.vertcat(X, *es)
    ref = ca.Function("ref", [xs, ths], [zr, ca.jacobian(zr, ca.vertcat(xs, ths))])
    z_ref, J_ref = (np.array(v) for v in ref(x, th))
    assert np.allclose(z, z_ref, rtol=1e-12, atol=1e-12)
    assert np.allclose(J, J_ref[:, list(dirs) + [dm.nx, dm.nx + 1]], rtol=1e-10, atol=1e-10)


@pytest.fixture(scope="module")
def native_record():
    """4 s at 100 Hz decimated to 25 Hz: four native command substeps per interval (the RK3 substeps)."""
    r = synthesize(SynthConfig(duration=4.0, rate=100.0, effects={"rotor_lag": (0.08,)}, sensors="imu_depth", seed=4))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    return decimate(r.data, 4), sig


def _three_step_interval(model, data):
    """The native-command record's discrete model in ``Kt_water``, ``dL_heave``, its free state directions,
    its 3-step interval functions, and their arguments at sample 20 (with a body velocity set, so the damping acts)."""
    dm = discrete_model(model, data.dt, data.output_names, ("Kt_water", "dL_heave"), substeps=data.input_substeps)
    dirs = tuple(int(i) for i in np.nonzero(~dm.fixed_mask(data))[0])
    fns = dm.interval_functions(3, dirs, 1, 1)
    x = dm.data_states(data)[:, 20]
    x[[model.index(n) for n in ("u", "v", "w")]] = (0.3, -0.1, 0.05)
    U, Uh, Y = dm.model_inputs(data)[:, 20:23], dm.output_inputs(data)[:, 20:23], data.outputs[:, 20:23]
    return dm, dirs, fns, (x, U, Uh, Y, dm.theta(model.p_nominal))


def test_approximate_interval_has_exact_values_and_a_close_jacobian(model, native_record):
    data, _ = native_record
    dm, dirs, fns, (x, U, Uh, Y, th) = _three_step_interval(model, data)
    assert dm.q == 4
    z, J = (np.array(v) for v in fns["G"](x, U, Uh, Y, th))
    zc, Jc = (np.array(v) for v in fns["Gc"](x, U, Uh, Y, th))
    assert np.array_equal(z, zc)                          # the same values (the exact RK3 substeps)
    err = np.linalg.norm(Jc - J) / np.linalg.norm(J)
    assert 1e-6 < err < 0.05                              # an approximation, a few per cent off
    # and the parameter columns of the per-sample Jacobians on their own equal those of the full ones
    Xs = dm.simulate(x, dm.model_inputs(data)[:, 20:40], th)
    lin = dm.jacobians(Xs, dm.model_inputs(data)[:, 20:40], th, Uh=dm.output_inputs(data)[:, 20:40], with_u=False)
    Bc, Dc = dm.param_jacobians(Xs, dm.model_inputs(data)[:, 20:40], th, dm.output_inputs(data)[:, 20:40], [1])
    assert np.allclose(Bc[:, :, 0], lin[1][:, :, 1], rtol=1e-12, atol=1e-14)
    assert np.allclose(Dc[:, :, 0], lin[4][:, :, 1], rtol=1e-12, atol=1e-14)


def test_approximate_jacobian_phase_reaches_the_exact_optimum(model, native_record, monkeypatch):
    data, sig = native_record
    train, _ = split_segments(data.n, 0.3)
    free = ("Kt_water", "dL_heave", "dL_yaw")
    monkeypatch.setattr(fitmod, "APPROX_JACOBIAN", False)
    a = fit_output_error(model, data, free, model.p_nominal, train, sig)
    monkeypatch.setattr(fitmod, "APPROX_JACOBIAN", True)
    b = fit_output_error(model, data, free, model.p_nominal, train, sig)
    assert a.success and b.success
    # the last steps use the exact Jacobian: the same optimum to a tiny fraction of a standard error
    assert np.all(np.abs(a.estimate - b.estimate) <= 0.01 * a.se_gn)
    assert abs(a.cost - b.cost) <= 1e-6 * a.cost


def test_cached_fit_equals_uncached_and_ipopt(model, short_record):
    data, sig = short_record
    train, _ = split_segments(data.n, 0.3)
    free = ("Kt_water", "dL_heave", "dL_yaw")
    fitmod._DM_CACHE.clear()
    a = fit_output_error(model, data, free, model.p_nominal, train, sig)
    n_cached = len(fitmod._DM_CACHE)
    b = fit_output_error(model, data, free, model.p_nominal, train, sig)       # reuses the cached functions
    assert len(fitmod._DM_CACHE) == n_cached
    assert discrete_model(model, data.dt, data.output_names, free, model.p_nominal) is \
        discrete_model(model, data.dt, data.output_names, free, model.p_nominal * 1.0)
    fitmod._DM_CACHE.clear()
    c = fit_output_error(model, data, free, model.p_nominal, train, sig)       # rebuilt from scratch
    assert a.success and b.success and c.success
    assert np.array_equal(a.estimate, b.estimate) and np.array_equal(a.estimate, c.estimate)
    assert np.array_equal(a.se_gn, c.se_gn) and a.cost == c.cost
    # the same optimum as IPOPT with the Gauss-Newton Hessian (an independent solver and derivative path)
    d = fit_output_error(model, data, free, model.p_nominal, train, sig, solver="ipopt")
    assert d.success
    # the Gauss-Newton fit stops by its statistical rule (fit.STOP_COST: a cost change far below the
    # residual variance), so it agrees with IPOPT to a tiny fraction of a standard error
    assert np.all(np.abs(a.estimate - d.estimate) <= 0.01 * a.se_gn)
    assert np.allclose(a.estimate, d.estimate, rtol=1e-4, atol=1e-9)
    assert abs(a.cost - d.cost) <= 1e-5 * d.cost


def test_tangent_interval_and_step_jacobians_equal_symbolic_jacobians(model, native_record):
    """The interval Jacobian and the per-sample step Jacobians, built by the chain rule through the
    stages' sparse Jacobians (RK3 native-command substeps here; RK4 in the test above), equal
    CasADi's jacobian of the same step to rounding, and their values are the step's exactly."""
    data, _ = native_record
    dm, dirs, fns, (x, U, Uh, Y, th) = _three_step_interval(model, data)
    z, J = (np.array(v) for v in fns["G"](x, U, Uh, Y, th))
    X0, E0 = (np.array(v) for v in fns["G0"](x, U, Uh, Y, th))
    assert np.array_equal(z, np.vstack([X0, E0]))
    xs, us, ths = ca.SX.sym("x", dm.nx), ca.SX.sym("u", dm.nu * dm.q, 3), ca.SX.sym("th", dm.np)
    X, es = xs, []
    for j in range(3):
        es.append(dm.output_error(dm.h(X, Uh[:, j], ths), Y[:, j]))
        X = dm.F(X, us[:, j], ths)
    zr = ca.vertcat(X, *es)
    ref = ca.Function("ref", [xs, us, ths], [ca.jacobian(zr, ca.vertcat(xs, ths))])
    J_ref = np.array(ref(x, U, th))[:, list(dirs) + [dm.nx, dm.nx + 1]]
    assert np.max(np.abs(J - J_ref)) <= 1e-12 * np.max(np.abs(J_ref))
    # per-sample Jacobians of the step (A, B_th and, with the inputs, B_u summed over the substeps)
    Xs = dm.simulate(x, dm.model_inputs(data)[:, 20:30], th)
    Us = dm.model_inputs(data)[:, 20:30]
    A, Bp, Bu, _, _, _ = dm.jacobians(Xs, Us, th, Uh=dm.output_inputs(data)[:, 20:30], with_u=True)
    x1, u1 = ca.SX.sym("x", dm.nx), ca.SX.sym("u", dm.nu * dm.q)
    Fx = dm.F(x1, u1, ths)
    jr = ca.Function("jr", [x1, u1, ths], [ca.jacobian(Fx, x1), ca.jacobian(Fx, ths), ca.jacobian(Fx, u1)])
    for k in range(Xs.shape[1]):
        a, b, c = (np.array(v) for v in jr(Xs[:, k], Us[:, k], th))
        c = c.reshape(dm.nx, dm.q, dm.nu).sum(axis=1)
        # (B_u: its rotor-speed columns, the only ones computed; the tilt-rate columns are zero)
        nr = fitmod.ROTOR_INPUTS
        for got, want in ((A[k], a), (Bp[k], b), (Bu[k][:, :nr], c[:, :nr])):
            assert np.max(np.abs(got - want)) <= 1e-12 * max(np.max(np.abs(want)), 1.0)
        assert np.all(Bu[k][:, nr:] == 0.0) and np.max(np.abs(c[:, nr:])) > 0
