"""Trim, exact linearization, LQR and time-varying LQR for the TJ-FlyingFish (issue 4).

Typical use::

    from tjff_ocp.control import TrimCondition, find_trim, linearize, weights, design_lqr
    trim = find_trim(model, TrimCondition("hover_water", z_n=1.0))
    design = design_lqr(linearize(model, trim), *weights(model, omega_range=trim.omega_range))

See docs/control.md.
"""
from tjff_ocp.control.closed_loop import (LinearFeedback, ToleranceResult, converged, perturbation_tolerance,
                                          saturation_bounds, simulate_closed_loop)
from tjff_ocp.control.linearize import Mode, format_modes, is_stabilizable, jacobian_functions, linearize, modal_analysis
from tjff_ocp.control.lqr import LqrDesign, bryson, default_max_deviation, default_max_input, design_lqr, weights
from tjff_ocp.control.spec import ControllerSpec, load_controller_spec
from tjff_ocp.control.trim import Trim, TrimCondition, find_trim, symmetric_water_tilt
from tjff_ocp.control.tvlqr import Reference, TvlqrGains, smooth_move_reference, tracking_law, tvlqr

__all__ = ["TrimCondition", "Trim", "find_trim", "symmetric_water_tilt", "linearize", "jacobian_functions",
           "modal_analysis", "format_modes", "is_stabilizable", "Mode", "bryson", "weights", "default_max_deviation",
           "default_max_input", "design_lqr", "LqrDesign", "LinearFeedback", "saturation_bounds",
           "simulate_closed_loop", "converged", "perturbation_tolerance", "ToleranceResult", "Reference",
           "TvlqrGains", "tvlqr", "tracking_law", "smooth_move_reference", "ControllerSpec", "load_controller_spec"]
