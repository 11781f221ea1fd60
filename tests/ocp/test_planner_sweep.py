"""The randomized sweep of the shipped maneuvers (issue 14, item 1): benchmarks/bench_planner_sweep.py.

Fast: the variants are reproducible from the seed, cover the ranges the issue lists, and pass the
pre-solve checks (so every variant is a sensible request). Slow: every family solves in >= 98 % of
its variants with the default settings, each trajectory checked from its trajectory.csv.
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# loaded by path: ``benchmarks`` is also the name of the tests/benchmarks package
_spec = importlib.util.spec_from_file_location("bench_planner_sweep", ROOT / "benchmarks" / "bench_planner_sweep.py")
_sweep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_sweep)
FAMILIES, SEED, run_variant, variants = _sweep.FAMILIES, _sweep.SEED, _sweep.run_variant, _sweep.variants
check_between_nodes = _sweep.check_between_nodes


def _value(v: dict, key: str) -> float:
    for o in v["overrides"]:
        k, val = o.split("=", 1)
        if k == key:
            return float(val)
    raise KeyError(key)


def test_variants_are_reproducible_and_cover_the_ranges():
    a, b = variants(SEED, 13), variants(SEED, 13)
    assert a == b and len(a) == 13 * len(FAMILIES)
    assert variants(SEED + 1, 13) != a
    # a family's variants do not depend on which other families are drawn
    assert variants(SEED, 13, ("dive",)) == [v for v in a if v["family"] == "dive"]
    we = [v for v in a if v["family"] == "water_exit"]
    depths = [_value(v, "phases.submerged.start.depth") for v in we]
    assert min(depths) >= 0.5 and max(depths) <= 3.0 and max(depths) - min(depths) > 1.5
    offs = [math.hypot(_value(v, "phases.airborne.end.x"), _value(v, "phases.airborne.end.y")) for v in we]
    assert max(offs) <= 3.0 + 1e-3 and max(offs) > 2.0
    rates = [_value(v, "phases.submerged.tilt_rate_max_deg_s") for v in we]
    assert 90 <= min(rates) and max(rates) <= 172


def test_every_variant_passes_the_pre_solve_checks():
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    params = None
    for v in variants(SEED, 13):
        path = ROOT / "problems" / f"{v['family']}.yaml"
        spec, vehicle = load_maneuver(path, v["overrides"])
        params = params or load_vehicle(vehicle)
        check_maneuver(spec, params, path, load_lines(path))


def test_the_between_node_check_flags_a_state_polynomial_overshoot():
    """The sweep's summary check: the state polynomials are bounded between the nodes (Bernstein
    rows), so the dive of seed 14 variant 12, whose roll left its 30 deg bound by 0.00218 rad in the
    airborne phase before those rows, fails it; IPOPT's ~1e-8 (measured <= 2.4e-8) passes."""
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vehicle = load_maneuver(ROOT / "problems" / "dive.yaml", [])
    params = load_vehicle(vehicle)

    def summary(e: float) -> dict:
        return {"max_excess_between_nodes": {"airborne": {
            "state.phi": {"max_excess": e, "component": "phi", "time_s": 0.8, "unit": "rad"},
            "input.omega_1": {"max_excess": 0.0, "component": "omega_1", "time_s": 0.1, "unit": "rad/s"}}}}

    assert check_between_nodes(summary(2.4e-8), spec, params) == []
    bad = check_between_nodes(summary(0.00218), spec, params)
    assert len(bad) == 1 and bad[0].startswith("airborne: state.phi polynomial leaves its bound by 0.00218")


def _assert_family_converges(fam: str, seed: int, per_family: int, out: Path) -> None:
    rr = [run_variant(v, out_dir=out) for v in variants(seed, per_family, (fam,))]
    ok = sum(r["ok"] for r in rr)
    bad = [(r["index"], r["status"], f"{r['resim_error']:.2e}", r["csv_problems"][:2]) for r in rr if not r["ok"]]
    # ok: IPOPT converged, every phase re-simulates within the file's tolerance, and the
    # trajectory.csv (state bounds to 1e-6, rotor medium rules, targets) and summary.json (controls
    # and states between nodes) are clean
    assert ok >= math.ceil(0.98 * len(rr)), f"{fam} seed {seed}: {ok}/{len(rr)} solved; failures {bad}"


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_randomized_sweep_converges_on_98_percent_of_each_family(tmp_path, family):
    """The benchmark's own variants (seed 14, 13 per family): 98 % of 13 is all 13."""
    _assert_family_converges(family, SEED, 13, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [SEED + 1, SEED + 2])
@pytest.mark.parametrize("family", FAMILIES)
def test_randomized_sweep_on_other_seeds(tmp_path, family, seed):
    """Other variants than the ones the policy was chosen on (seeds 15 and 16, 25 per family),
    solved as ``tjff-ocp solve`` solves them (the library of solved neighbours included)."""
    _assert_family_converges(family, seed, 25, tmp_path)
