"""Studies: parameter sweeps and Monte-Carlo campaigns of solves, LQR designs and TVLQR tracking runs.

A study file (YAML, :mod:`tjff_ocp.study.spec`) names a base spec and what varies; the cases are
drawn by :mod:`tjff_ocp.study.sampling`, run on a local process pool or a Dask cluster by
:mod:`tjff_ocp.study.runner` and written row by row to Parquet and CSV by
:mod:`tjff_ocp.study.results`; :mod:`tjff_ocp.study.plots` draws the response and success-rate maps.

>>> from tjff_ocp.study import load_study, run_study, read_results
"""
from tjff_ocp.study.results import read_results
from tjff_ocp.study.runner import run_study
from tjff_ocp.study.spec import Study, load_study

__all__ = ["Study", "load_study", "run_study", "read_results"]
