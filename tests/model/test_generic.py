"""Generic terms (model.generic): nominal model unchanged without them, exact wrench with them, vehicle-file round trip."""
import numpy as np
import pytest
import yaml

from tjff_ocp.errors import ParameterFileError
from tjff_ocp.model import build_model
from tjff_ocp.model.generic import FEATURES, TARGETS, GenericTerm, coefficient_unit, term_words
from tjff_ocp.model.kinematics import Rzyx
from tjff_ocp.model.propulsion import rotor_positions, thrust_directions
from tjff_ocp.params import DEFAULT_VEHICLE, generic_terms_dict, load_vehicle

TETHER = GenericTerm("x_n", "x_n", -1.1, 1.0, "tether")
ROTOR3 = GenericTerm("rotor_3", "thrust_3", -0.25, 0.0, "damaged propeller")


def _state(model):
    x = model.state_vector(x_n=0.3, y_n=-0.2, z_n=1.0, phi=0.1, theta=-0.05, psi=0.6, u=0.1, v=-0.05, w=0.02,
                           p=0.1, q=-0.2, r=0.3)
    x[12:16] = [1.6, 1.5, -1.6, -1.7]
    return x


def test_no_terms_is_the_nominal_model():
    p = load_vehicle()
    m = build_model(p)
    x, u = _state(m), m.input_vector([22.0, 21.0, 23.0, 20.0], [0.1, -0.1, 0.2, 0.0])
    assert np.array(m.output("tau_generic")(x, u)).ravel().tolist() == [0.0] * 6
    # f is M^-1 (tau_p - C_RB nu - C_A nu - D nu - g) exactly (deep water, no current)
    nu = x[6:12]
    t = {k: np.array(m.terms[k](x)) for k in ("M", "C_RB", "C_A", "D", "g")}
    rhs = np.array(m.terms["tau_p"](x, u)).ravel() - (t["C_RB"] + t["C_A"] + t["D"]) @ nu - t["g"].ravel()
    assert np.allclose(np.array(m.f(x, u)).ravel()[6:12], np.linalg.solve(t["M"], rhs), rtol=1e-12, atol=1e-12)
    # a term with coefficient zero leaves f bit-for-bit unchanged
    m0 = build_model(p.replace(generic_terms=(GenericTerm("surge", "u|u|", 0.0),)))
    assert np.array_equal(np.array(m0.f(x, u)), np.array(m.f(x, u)))
    assert len(m0.param_names) == m.np + 2 and m0.param_names[-2:] == ("gen_1", "gen_1_x0")


def test_terms_add_the_expected_wrench():
    p = load_vehicle()
    m = build_model(p)
    mg = build_model(p.replace(generic_terms=(TETHER, ROTOR3)))
    x, u = _state(m), m.input_vector(22.0)
    R = np.array(Rzyx(*x[3:6]))
    T3 = float(np.array(m.output("thrust")(x, u)).ravel()[2])
    d3 = np.array(thrust_directions(x[12:16])[2]).ravel()
    r3 = np.array(rotor_positions(p.arm_length)[2]).ravel()
    w = np.concatenate([R.T @ np.array([-1.1 * (0.3 - 1.0), 0, 0]), np.zeros(3)])
    w += -0.25 * T3 * np.concatenate([d3, np.cross(r3, d3)])
    M = np.array(m.terms["M"](x))
    dnu = np.array(mg.f(x, u)).ravel()[6:12] - np.array(m.f(x, u)).ravel()[6:12]
    assert np.allclose(M @ dnu, w, rtol=1e-10, atol=1e-12)
    assert abs(w[0]) > 0.1            # the check is not vacuous
    # the coefficients are parameters of f_p: gen_1 doubled doubles the tether's part
    i = mg.param_names.index("gen_1")
    pp = mg.p_nominal.copy()
    pp[i] *= 2
    d2 = np.array(mg.f_p(x, u, pp)).ravel()[6:12] - np.array(mg.f(x, u)).ravel()[6:12]
    assert np.allclose(M @ d2, np.concatenate([R.T @ np.array([-1.1 * (0.3 - 1.0), 0, 0]), np.zeros(3)]), atol=1e-12)


def test_units_and_words():
    assert coefficient_unit("x_n", "x_n") == "N/m"
    assert coefficient_unit("surge", "u") == "N/(m/s)"
    assert coefficient_unit("yaw", "r") == "N m/(rad/s)"
    assert coefficient_unit("rotor_2", "thrust_2") == "1"
    assert coefficient_unit("rotor_tilt_2", "thrust_2") == "rad"
    assert coefficient_unit("z_n", "1") == "N"
    assert "spring or tether pulling toward x_n = 1 m" in term_words(TETHER)
    assert "rotor 3 thrust 0.75 x nominal" in term_words(ROTOR3)
    assert len(TARGETS) == 26 and "u*q" in FEATURES
    assert coefficient_unit("yaw_n", "psi") == "N m/rad"
    assert "twisting cable or a yaw spring turning back toward psi = 0.2 rad" in \
        term_words(GenericTerm("yaw_n", "psi", -0.12, 0.2))


def test_yaw_spring_about_the_vertical_acts_in_roll_and_pitch_when_tilted():
    """A twisting cable's moment -k (psi - psi0) about the NED vertical: in the body frame R_nb^T e_z times it
    (a tilted body feels it partly in roll and pitch)."""
    p = load_vehicle()
    m = build_model(p)
    mg = build_model(p.replace(generic_terms=(GenericTerm("yaw_n", "psi", -0.12, 0.2),)))
    x, u = _state(m), m.input_vector(22.0)
    R = np.array(Rzyx(*x[3:6]))
    M = np.array(m.terms["M"](x))
    dnu = np.array(mg.f(x, u)).ravel()[6:12] - np.array(m.f(x, u)).ravel()[6:12]
    w = np.concatenate([np.zeros(3), R.T @ np.array([0.0, 0.0, -0.12 * (x[5] - 0.2)])])
    assert np.allclose(M @ dnu, w, rtol=1e-10, atol=1e-12)
    assert abs(w[3]) > 1e-3 * abs(w[5]) > 0      # tilted: a roll part (the check is not vacuous)


def _write(tmp_path, terms):
    d = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    d.setdefault("effects", {})["generic_terms"] = terms
    f = tmp_path / "v.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    return f


def test_vehicle_file_round_trip(tmp_path):
    src = "identified: test"
    f = _write(tmp_path, generic_terms_dict((TETHER, ROTOR3), src))
    p = load_vehicle(f)
    assert p.generic_terms == (TETHER, ROTOR3)
    m, m0 = build_model(p), build_model(load_vehicle())
    x, u = _state(m0), m0.input_vector(22.0)
    assert np.max(np.abs(np.array(m.f(x, u)) - np.array(m0.f(x, u)))) > 0.1


@pytest.mark.parametrize("term, msg", [
    ({"target": "x_n", "feature": "x_n", "coefficient": {"value": -1.1, "unit": "N", "source": "assumed: t"}},
     "coefficient unit must be 'N/m'"),
    ({"target": "bow", "feature": "x_n", "coefficient": {"value": -1.1, "unit": "N/m", "source": "assumed: t"}},
     "target must be one of"),
    ({"target": "x_n", "feature": "x", "coefficient": {"value": -1.1, "unit": "N/m", "source": "assumed: t"}},
     "feature must be one of"),
    ({"target": "x_n", "feature": "1", "coefficient": {"value": 1, "unit": "N", "source": "assumed: t"},
      "anchor": {"value": 2.0, "unit": "1", "source": "assumed: t"}}, "a constant feature takes no anchor"),
    ({"target": "x_n", "feature": "x_n", "coefficient": {"value": "a", "unit": "N/m", "source": "assumed: t"}},
     "coefficient value must be a finite number"),
])
def test_bad_terms_give_one_line_errors(tmp_path, term, msg):
    f = _write(tmp_path, [term])
    with pytest.raises(ParameterFileError) as e:
        load_vehicle(f)
    s = str(e.value)
    assert msg in s and "effects.generic_terms[0]" in s and "\n" not in s and str(f) in s


def test_linearize_sees_the_spring():
    """`linearize` (control.linearize) works on model.f: a tether spring adds M^-1 [-k; 0] to d nu_dot / d x_n."""
    from tjff_ocp.control.linearize import linearize
    p = load_vehicle()
    m, mg = build_model(p), build_model(p.replace(generic_terms=(TETHER,)))
    x, u = m.state_vector(x_n=1.0, z_n=1.0), m.input_vector(22.0)     # at the anchor: no force, no attitude term
    x[12:16] = [1.6, 1.6, -1.6, -1.6]
    A0, A1 = np.asarray(linearize(m, x, u).A), np.asarray(linearize(mg, x, u).A)
    M = np.array(m.terms["M"](x))
    expect = np.linalg.solve(M, np.array([-1.1, 0, 0, 0, 0, 0]))
    assert np.allclose(A1[6:12, 0] - A0[6:12, 0], expect, rtol=1e-9, atol=1e-12)
    assert np.allclose(np.delete(A1, 0, axis=1), np.delete(A0, 0, axis=1), atol=1e-12)
