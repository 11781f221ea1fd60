"""Native sensor rates: each channel compared at its own samples (Dataset.mask), the noise floor on
native samples, and a mask-aware decimation (issue 13)."""
import dataclasses

import numpy as np
import pytest

from tjff_ocp.ident.data import dataset_noise_floor, decimate, noise_floor
from tjff_ocp.ident.fit import fit_output_error
from tjff_ocp.ident.pipeline import split_segments
from tjff_ocp.ident.residual import error_table
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize


@pytest.fixture(scope="module")
def record():
    r = synthesize(SynthConfig(duration=5.0, rate=20.0, effects={"current": DEFAULT_VALUES["current"]},
                               sensors="imu_depth", seed=2))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    return r.data, sig


def _slow_depth(data, every=4, garbage=None):
    """z measured on every ``every``-th sample only; the other grid points hold garbage or a
    linear interpolation (what a resampling importer would invent)."""
    iz = data.output_names.index("z")
    mask = np.ones(data.outputs.shape, bool)
    mask[iz] = False
    mask[iz, ::every] = True
    Y = data.outputs.copy()
    k = np.flatnonzero(mask[iz])
    Y[iz] = np.interp(np.arange(data.n), k, Y[iz, k]) if garbage is None else np.where(mask[iz], Y[iz], garbage)
    return dataclasses.replace(data, outputs=Y, mask=mask), iz


def test_noise_floor_on_native_samples_not_on_interpolated(record):
    data, sig = record
    d, iz = _slow_depth(data, every=4)
    # third differences of a linear interpolation vanish: the 0.0 noise estimate of a resampled channel
    assert noise_floor(d.outputs)[iz] < 1e-6 * sig[iz]
    assert dataset_noise_floor(d)[iz] > 0.5 * sig[iz]
    d, iz = _slow_depth(data, every=2)
    assert noise_floor(d.outputs)[iz] < 0.5 * sig[iz]
    assert 0.6 * sig[iz] < dataset_noise_floor(d)[iz] < 1.6 * sig[iz]


def test_fit_compares_each_channel_at_its_own_samples(model, record):
    """Garbage at the unmeasured grid points of z changes nothing: the fit and its error table use
    the measured samples only (the same estimate as with interpolated filler)."""
    data, sig = record
    train, hold = split_segments(data.n, 0.3)
    free = ("Kt_water", "dL_heave")
    d_int, iz = _slow_depth(data)
    d_bad, _ = _slow_depth(data, garbage=1e3)
    a = fit_output_error(model, d_int, free, model.p_nominal, train, sig)
    b = fit_output_error(model, d_bad, free, model.p_nominal, train, sig)
    assert a.success and b.success
    assert np.allclose(a.estimate, b.estimate, rtol=1e-6)
    assert np.all(np.isfinite(b.se_gn)) and np.all(b.se_gn > 0)
    n_meas = int(sum(d_bad.mask[:, i0:i1].sum() for i0, i1 in train))
    assert b.n_res == n_meas
    # whitened cost per measured residual near 1 (white noise of the stated sigma), not 1e9
    assert 0.5 < b.cost / b.n_res < 2.0
    tab, _, R = error_table(model, d_bad, b.p, hold, sig)
    assert np.all(np.isfinite(tab.rmse_free)) and tab.rmse_free[iz] < 10 * sig[iz]
    assert np.all(R[0][iz][~d_bad.mask[iz, hold[0][0]:hold[0][1]]] == 0.0)


def test_decimate_keeps_every_native_sample_of_a_slow_channel(record):
    data, _ = record
    d, iz = _slow_depth(data, every=5)
    dd = decimate(d, 2)
    kept = dd.native("z")
    orig = d.native("z")
    # every measured z sample survives at the new grid point nearest to it (within half an interval)
    assert kept[0].size == np.sum(orig[0] <= dd.t[-1] + 1e-9)
    assert np.all(np.isin(kept[1], orig[1]))
    assert np.all(np.abs(np.interp(kept[0], orig[0], orig[0]) - kept[0]) <= dd.dt / 2 + 1e-9)
    assert dd.mask[data.output_names.index("p")].all()
