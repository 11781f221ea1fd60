"""Direct-collocation optimal control: a declarative multi-phase problem, swappable transcriptions
(Hermite-Simpson, Legendre-Gauss-Radau), IPOPT on an expanded SX NLP, verification by
re-simulation and h-mesh refinement.

>>> from tjff_ocp.ocp import OcpProblem, Duration, Radau, solve
"""
from tjff_ocp.ocp.methods import HermiteSimpson, Method, Radau, method_from_dict
from tjff_ocp.ocp.problem import Duration, OcpProblem, Phase
from tjff_ocp.ocp.solution import PhaseSolution, Solution, load_solution
from tjff_ocp.ocp.solve import solve
from tjff_ocp.ocp.transcription import Transcription, clear_cache, transcribe

__all__ = ["OcpProblem", "Phase", "Duration", "Method", "HermiteSimpson", "Radau", "method_from_dict",
           "solve", "Solution", "PhaseSolution", "load_solution", "transcribe", "Transcription",
           "clear_cache"]
