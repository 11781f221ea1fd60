"""Tracing building blocks: structural identifiability from projected sensitivities, the lag
secant direction, canonical correlation of candidate directions."""
import numpy as np
import pytest

from tjff_ocp.ident.trace import IDENT_TOL, _lag_shift, canonical_correlation, identifiability


def test_identifiability_refuses_directions_absorbed_by_the_initial_states():
    rng = np.random.default_rng(0)
    B = rng.standard_normal((400, 6))                      # initial states and free parameters
    c_absorbed = B @ rng.standard_normal((6, 1))   # exactly in span(B): like vc_n on IMU data
    c_free = rng.standard_normal((400, 1))                 # an independent direction
    c_dup = 2.0 * c_free + 1e-9 * rng.standard_normal((400, 1))   # duplicates the independent one
    C = np.hstack([c_absorbed, c_free, c_dup])
    rel, keep, crlb = identifiability(C, B, ("vc_n", "vc_d", "vc_dup"))
    assert rel[0] < 1e-8 and rel[1] > 0.5
    assert keep.tolist() == [False, True, False]            # the duplicate is dropped for joint rank
    assert np.isfinite(crlb[1]) and crlb[0] > 1e6
    # a direction that keeps a small but real part is kept
    c_small = c_absorbed + 10 * IDENT_TOL * np.linalg.norm(c_absorbed) / np.sqrt(400) * rng.standard_normal((400, 1))
    _, keep2, _ = identifiability(c_small, B, ("x",))
    assert keep2[0]


def test_lag_secant_tends_to_the_small_lag_derivative():
    dt = 0.01
    t = np.arange(0, 4, dt)
    cmd = np.sin(2 * np.pi * 0.5 * t)[None]
    d = _lag_shift(cmd, dt, 1e-4, ramp=True)
    backward = np.diff(cmd[0]) / dt                          # the slope of the ramp just ended
    assert np.allclose(d[0, 1:], -backward, atol=1e-3 * np.pi)
    # at finite tau the secant is the true lag difference per unit tau: exact first-order response
    tau = 0.2
    d = _lag_shift(cmd, dt, tau, ramp=True)
    w = 2 * np.pi * 0.5
    steady = (np.sin(w * t - np.arctan(w * tau)) / np.sqrt(1 + (w * tau) ** 2) - cmd[0]) / tau
    assert np.allclose(d[0, 300:], steady[300:], atol=2e-3)


def test_canonical_correlation():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((300, 2))
    assert abs(canonical_correlation(A, A @ np.array([[1.0], [2.0]])) - 1.0) < 1e-12
    assert canonical_correlation(A, rng.standard_normal((300, 1))) < 0.3


def test_window_sensitivities_reuse_the_segment_jacobians(model):
    """The identifiability windows slice the training segment's per-sample Jacobians instead of
    evaluating them again: the sensitivities must be the same numbers as a fresh evaluation."""
    from tjff_ocp.ident.candidates import candidate
    from tjff_ocp.ident.fit import discrete_model, initial_trajectory
    from tjff_ocp.ident.synth import SynthConfig, synthesize
    from tjff_ocp.ident.trace import _segment_sensitivities

    data = synthesize(SynthConfig(duration=4.0, rate=20.0, sensors="imu_depth", seed=4)).data
    free = ("Kt_water", "dL_heave")
    cands = [candidate("buoyancy"), candidate("servo_lag"), candidate("rotor_lag")]
    seg = (0, data.n)
    dm = discrete_model(model, data.dt, data.output_names, free, model.p_nominal)
    X = initial_trajectory(dm, data, dm.theta(model.p_nominal), seg)
    lin: list = []
    _segment_sensitivities(model, data, model.p_nominal, free, cands, seg, X, lin_out=lin)
    a, b = 20, 60
    fresh = _segment_sensitivities(model, data, model.p_nominal, free, cands, (a, b), X[:, a:b])
    reused = _segment_sensitivities(model, data, model.p_nominal, free, cands, (a, b), X[:, a:b],
                                    lin=tuple(blk[a:b] for blk in lin[0]))
    assert np.array_equal(fresh[0], reused[0]) and np.array_equal(fresh[1], reused[1])
    assert set(fresh[2]) == {"buoyancy", "servo_lag", "rotor_lag"}
    for k in fresh[2]:
        assert np.array_equal(fresh[2][k], reused[2][k])
        assert np.linalg.norm(fresh[2][k]) > 0


def test_effective_number_of_tests():
    """Li-Ji effective number: 1 for identical tests, their number for orthogonal ones, in between
    for correlated ones (the grid values of a shape profile)."""
    from tjff_ocp.ident.trace import effective_number_of_tests
    rng = np.random.default_rng(1)
    a = rng.standard_normal((500, 1))
    assert effective_number_of_tests([a, 2 * a, -a]) == pytest.approx(1.0)
    Q, _ = np.linalg.qr(rng.standard_normal((500, 4)))
    assert effective_number_of_tests([Q[:, [k]] for k in range(4)]) == pytest.approx(4.0)
    near = [a + 0.3 * rng.standard_normal((500, 1)) for _ in range(6)]
    m = effective_number_of_tests(near)
    assert 1.0 < m < 3.0
    assert effective_number_of_tests([a]) == 1.0


def test_score_test_uses_only_the_native_samples(model):
    """A record whose channels are measured at only half of the grid points (a log import's native-sample
    mask; the other points hold interpolated values for the state guesses only) must give the score test
    the same one-step estimate and gain as the fully measured record: the fit's residual is zero at the
    unmeasured points, so their sensitivity rows must not count either (with them the estimate and the
    gain come out about half as large)."""
    import dataclasses

    from tjff_ocp.ident.candidates import candidate
    from tjff_ocp.ident.data import noise_floor
    from tjff_ocp.ident.fit import fit_output_error
    from tjff_ocp.ident.residual import error_table
    from tjff_ocp.ident.synth import SynthConfig, synthesize
    from tjff_ocp.ident.trace import score_candidates

    data = synthesize(SynthConfig(duration=8.0, rate=20.0, effects={"buoyancy": (8e-5,)}, seed=3)).data
    sig = noise_floor(data.outputs)
    n = data.n
    train, hold = [(0, int(0.7 * n))], [(int(0.7 * n), n)]
    mask = np.random.default_rng(0).random(data.outputs.shape) < 0.5
    mask[:, 0] = True
    k = np.arange(n)
    Y = np.array([np.interp(k, k[m], y[m]) for y, m in zip(data.outputs, mask)])
    masked = dataclasses.replace(data, outputs=Y, mask=mask)
    out = []
    for d in (data, masked):
        f = fit_output_error(model, d, ("Kt_water",), model.p_nominal, train, sig)
        assert f.success
        _, X, R = error_table(model, d, f.p, hold, sig)
        out.append(score_candidates(model, d, f, ("Kt_water",), [candidate("buoyancy")], hold, X, R)[0])
    full, half = out
    assert full.delta[0] > 4e-5                        # the effect is seen (truth 8e-5 m^3, partly in Kt)
    assert 0.8 < half.delta[0] / full.delta[0] < 1.25, (half.delta, full.delta)
    assert 0.8 < half.train_gain / full.train_gain < 1.25, (half.train_gain, full.train_gain)
    assert 0.8 < half.effect_size / full.effect_size < 1.25, (half.effect_size, full.effect_size)
