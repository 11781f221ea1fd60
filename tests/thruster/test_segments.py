"""Steady-state segment detection on throttle staircases."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.thruster.bench import align_to_force_time
from tjff_ocp.thruster.filtering import design_lowpass, zero_phase_filter
from tjff_ocp.thruster.segments import SegmentOptions, find_steady_segments
from tjff_ocp.thruster.synth import preset, staircase, synth_bench


def _prepared(medium: str, **changes):  # type: ignore[no-untyped-def]
    spec = preset(medium, seed=2, **changes)
    data = synth_bench(spec)
    omega, throttle = align_to_force_time(data)
    f = zero_phase_filter(design_lowpass(data.fs), np.vstack((data.thrust, data.torque)))
    return spec, data, omega, throttle, f


@pytest.mark.parametrize("medium", ["water", "air"])
@pytest.mark.parametrize("use_throttle", [True, False])
def test_staircase_segments_levels_and_directions(medium: str, use_throttle: bool) -> None:
    spec, data, omega, throttle, f = _prepared(medium)
    segs = find_steady_segments(data.t, omega, f[0], f[1], throttle if use_throttle else None)
    fitted = [s for s in segs if s.direction != "rest"]
    levels, dirs = staircase(spec)
    # every held throttle level (8 up, 7 down) is found once, in order, with its direction
    assert [s.direction for s in fitted] == ["up"] * spec.n_levels + ["down"] * (spec.n_levels - 1)
    assert all(s.direction == "rest" for s in segs if s.omega < 1.0)
    edges = np.concatenate(([0.0], np.cumsum([spec.rest] + [spec.hold] * (levels.size - 2) + [spec.rest])))
    for s, k in zip(fitted, range(1, levels.size - 1)):
        # inside its hold, after the rotor settled (5 time constants) and long enough
        assert edges[k] + 3 * spec.tau_rotor < s.t_start < s.t_stop < edges[k + 1]
        assert s.t_stop - s.t_start >= SegmentOptions().min_duration
        # the segment mean is the settled speed of that level
        settled = omega[(data.t > edges[k] + 8 * spec.tau_rotor) & (data.t < edges[k + 1])]
        assert s.omega == pytest.approx(np.mean(settled), rel=2e-3)
        if use_throttle:
            assert s.throttle == pytest.approx(levels[k])


def test_no_segments_in_a_sweep_and_in_too_short_holds() -> None:
    t = np.arange(0.0, 20.0, 1e-3)
    omega = 30.0 + 20.0 * np.sin(2 * np.pi * 0.2 * t)  # a continuous speed sweep
    thrust = 9e-3 * omega ** 2
    assert find_steady_segments(t, omega, thrust, 0.01 * thrust) == []
    spec, data, omega2, thr2, f = _prepared("water", hold=1.0, rest=1.0)
    assert find_steady_segments(data.t, omega2, f[0], f[1], thr2) == []  # 1 s holds < settle + 1 s
    segs = find_steady_segments(data.t, omega2, f[0], f[1], thr2, SegmentOptions(min_duration=0.3, window=0.3, trim=0.05))
    assert len([s for s in segs if s.direction != "rest"]) == 2 * spec.n_levels - 1
