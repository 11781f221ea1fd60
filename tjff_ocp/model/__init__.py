"""Symbolic CasADi model of the TJ-FlyingFish: one module per Fossen term, assembled in ``vehicle``."""
from tjff_ocp.model.parameters import param_entries, param_vector, params_from_vector
from tjff_ocp.model.vehicle import INPUT_NAMES, BASE_STATE_NAMES, VehicleModel, build_model

__all__ = ["build_model", "VehicleModel", "BASE_STATE_NAMES", "INPUT_NAMES", "param_entries",
           "param_vector", "params_from_vector"]
