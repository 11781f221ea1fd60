"""Peer formulations of our problems for the side-by-side benchmark (``benchmarks/compare_peers.py``):
plain CasADi ``Opti`` (:mod:`benchmarks.peers.opti_radau`) and rockit
(:mod:`benchmarks.peers.rockit_radau`), both derived from the parsed :class:`tjff_ocp.ocp.OcpProblem`.
"""
