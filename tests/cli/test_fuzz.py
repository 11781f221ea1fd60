"""Property-based fuzzing (Hypothesis) of the file schemas and readers, in-process and bounded.

Properties: whatever the bytes, text or data, a reader or schema either accepts the input or raises
the project's typed error (:class:`~tjff_ocp.errors.TjffError`) whose message is one line and names
the file; never another exception, never a hang (the YAML loader's node budget), never a NaN or inf
in an accepted schema.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tjff_ocp.errors import InputFileError, TjffError
from tjff_ocp.limits import LIMITS, argtype
from tjff_ocp.ocp.spec import ManeuverSpec, apply_overrides
from tjff_ocp.params import VehicleFile
from tjff_ocp.sim_spec import SimulationSpec
from tjff_ocp.yamlio import load_yaml, parse_yaml_text, validate_data

ROOT = Path(__file__).resolve().parents[2]
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20))
json_like = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                          st.dictionaries(st.text(max_size=8), inner, max_size=5)),
                         max_leaves=25)


def _one_line(err: BaseException, where: str) -> None:
    text = str(err)
    assert "\n" not in text, text
    assert where in text, text


def _finite_floats(obj) -> bool:  # type: ignore[no-untyped-def]
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite_floats(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_finite_floats(v) for v in obj)
    return True


@FUZZ
@given(st.text(max_size=300))
def test_yaml_text_is_data_or_one_line_error(text):
    try:
        data, lines = parse_yaml_text(text, "fuzz.yaml")
    except InputFileError as err:
        _one_line(err, "fuzz.yaml")
        return
    assert all(isinstance(v, int) and v >= 1 for v in lines.values())


@FUZZ
@given(st.binary(max_size=400))
def test_any_bytes_as_yaml_file(tmp_path, raw):
    p = tmp_path / "f.yaml"
    p.write_bytes(raw)
    try:
        load_yaml(p)
    except InputFileError as err:
        _one_line(err, "f.yaml")


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 10), st.integers(2, 9))
def test_alias_bombs_are_refused_fast(levels, width):
    names = [f"a{i}" for i in range(levels)]
    text = f"{names[0]}: &{names[0]} [x, x]\n" + "".join(
        f"{n}: &{n} [{', '.join([f'*{p}'] * width)}]\n" for p, n in zip(names, names[1:]))
    try:
        data, _ = parse_yaml_text(text, "bomb.yaml")
    except InputFileError as err:
        _one_line(err, "bomb.yaml")
        assert width ** (levels - 1) * 2 > 10_000  # only refused when it really expands
        return
    assert width ** (levels - 1) * 2 <= 100_000


@FUZZ
@given(json_like)
def test_schemas_accept_or_one_line_error(data):
    for model in (SimulationSpec, ManeuverSpec, VehicleFile):
        try:
            spec = validate_data(data, model, "s.yaml")
        except InputFileError as err:
            _one_line(err, "s.yaml")
        else:
            assert _finite_floats(spec.model_dump())


def _leaves(obj, path=()):  # type: ignore[no-untyped-def]
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, path + (i,))
    else:
        yield path


def _mutated(base, data):  # type: ignore[no-untyped-def]
    leaves = list(_leaves(base))
    out = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(leaves))
        cur = out
        for k in path[:-1]:
            cur = cur[k]
        cur[path[-1]] = data.draw(st.one_of(scalars, st.sampled_from([math.nan, math.inf, -1e9, 1e9, 0, -1, "",
                                                                      [], {}, True])))
    return out


MANEUVER = yaml.safe_load((ROOT / "problems" / "water_exit.yaml").read_text())
SIMULATION = yaml.safe_load((ROOT / "problems" / "simulate_float.yaml").read_text())
VEHICLE = yaml.safe_load((ROOT / "problems" / "vehicles" / "tjff.yaml").read_text())


@FUZZ
@given(st.data())
def test_mutated_shipped_files_accept_or_one_line_error(data):
    for base, model in ((MANEUVER, ManeuverSpec), (SIMULATION, SimulationSpec), (VEHICLE, VehicleFile)):
        mutated = _mutated(base, data)
        try:
            spec = validate_data(mutated, model, "m.yaml")
        except InputFileError as err:
            _one_line(err, "m.yaml")
        else:
            assert _finite_floats(spec.model_dump())


@settings(max_examples=25, deadline=None)
@given(st.lists(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_.[]0123\n", min_size=1, max_size=12), min_size=1,
                max_size=3), st.text(max_size=12))
def test_set_overrides_accept_or_one_line_error(keys, value):
    items = [f"{k}={value}" for k in keys]
    try:
        data = apply_overrides(MANEUVER, items, "w.yaml", ManeuverSpec)
        validate_data(data, ManeuverSpec, "w.yaml")
    except InputFileError as err:
        _one_line(err, "w.yaml")


@FUZZ
@given(st.text(max_size=600))
def test_data_csv_reader(tmp_path, text):
    from tjff_ocp.ident.data import read_data_csv

    p = tmp_path / "d.csv"
    p.write_text("t [s],omega_1 [rad/s],omega_2,omega_3,omega_4,beta_1,beta_2,beta_3,beta_4,phi,theta,psi\n" + text)
    try:
        read_data_csv(p, verbose=False)
    except TjffError as err:
        _one_line(err, "d.csv")


@FUZZ
@given(st.binary(max_size=600))
def test_bench_and_data_readers_on_bytes(tmp_path, raw):
    from tjff_ocp.ident.data import read_data_csv
    from tjff_ocp.thruster.bench import read_bench_csv

    p = tmp_path / "b.csv"
    p.write_bytes(raw)
    for reader in (read_bench_csv, lambda q: read_data_csv(q, verbose=False)):
        try:
            reader(p)
        except TjffError as err:
            _one_line(err, "b.csv")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=0, max_size=300))
def test_ulog_reader_on_bytes(tmp_path, raw):
    from tjff_ocp.ident.ulog import read_ulog

    p = tmp_path / "l.ulg"
    p.write_bytes(b"ULog\x01\x12\x35" + raw if raw[:1] == b"\x00" else raw)
    try:
        read_ulog(p)
    except TjffError as err:
        _one_line(err, "l.ulg")


@FUZZ
@given(st.sampled_from(sorted(LIMITS)), st.one_of(st.text(max_size=10), st.floats().map(repr)))
def test_option_ranges(name, text):
    import argparse

    parse = argtype(name)
    try:
        v = parse(text)
    except argparse.ArgumentTypeError as err:
        assert "\n" not in str(err)
        return
    assert LIMITS[name].ok(v)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e400", "-0", "0x10", "1_000"])
def test_option_ranges_edge_values(value):
    import argparse

    try:
        v = argtype("duration")(value)
    except argparse.ArgumentTypeError:
        return
    assert 0 < v <= 3600
