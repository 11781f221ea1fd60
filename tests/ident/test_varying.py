"""A current that changes during the record, told apart from a force that changes during the record
(``tjff_ocp.ident.varying``), on records of the blind evaluation's independent truth (``benchmarks/blind/truth.py``:
its current varies by +-20 % over 45 s, its drift force rises linearly along a fixed NED direction). Seeds the
blind benchmark does not draw. The model is the nominal one with the truth's mean current (no fit: the test
alone is checked here; the loop's use of it is in ``test_combined.py``)."""
from __future__ import annotations

import numpy as np
from blind_records import Effect, truth_record
from tjff_ocp.ident.cli import _prepare
from tjff_ocp.ident.data import dataset_from_columns
from tjff_ocp.ident.pipeline import _model, split_segments
from tjff_ocp.ident.varying import FORCE_SHARE_MAX, slow_current_test
from tjff_ocp.params import load_vehicle

V, CHI = 0.12, 0.7


def _test(effect: Effect, vc: tuple[float, float]):
    rec = truth_record([effect], "full_state", "doublets", seed=4242, duration=30.0)
    data, sigma = _prepare(dataset_from_columns(rec.columns, source="<truth>"), 25.0)
    m = _model(load_vehicle())
    p = m.p_nominal.copy()
    p[m.param_names.index("vc_n")], p[m.param_names.index("vc_e")] = vc
    _, hold = split_segments(data.n, 0.3)
    return slow_current_test(m, data, p, [(0, data.n)], hold, sigma), data


def test_a_varying_current_is_a_current_and_its_change_is_measured():
    res, data = _test(Effect("current", {"V": V, "chi": CHI}), (V * np.cos(CHI), V * np.sin(CHI)))
    assert res.varying, res.reason
    # the current model explains a fifth or more of the k-step residual on every fold, the force model a tenth of that
    assert np.all(res.gain_current > 0.15), res.gain_current
    assert np.all(res.gain_force < FORCE_SHARE_MAX * res.gain_current), (res.gain_current, res.gain_force)
    assert np.all(res.gain_force < 0.1), res.gain_force
    # the truth's change: 0.2 V sin(2 pi t / 45 s) along chi, up to 0.024 m/s over the 30 s record
    assert 0.016 <= res.amplitude <= 0.032, res.amplitude
    t = res.knots
    truth = 0.2 * V * np.sin(2 * np.pi * t / 45.0)
    along = res.dvc[0] * np.cos(CHI) + res.dvc[1] * np.sin(CHI)
    # the fitted change follows the truth's up to a constant (the mean is the model's)
    assert np.corrcoef(along, truth)[0, 1] > 0.9, (along, truth)
    assert len(res.r_k_corrected) == 1 and res.r_k_corrected[0].shape[0] == len(data.output_names)


def test_a_drift_force_of_similar_size_is_not_a_current():
    """A paying-out cable: 0.5 N at the end of the record along the same direction (the current's damping force
    at 0.12 m/s is about 0.1-0.3 N): the force model explains most of the residual, the current model little."""
    res, _ = _test(Effect("drift_force", {"F1": 0.5, "dir": CHI}, in_library=False), (0.0, 0.0))
    assert not res.varying, res.reason
    assert np.all(res.gain_force > 0.6), res.gain_force
    assert np.all(res.gain_current < FORCE_SHARE_MAX * res.gain_force), (res.gain_current, res.gain_force)
