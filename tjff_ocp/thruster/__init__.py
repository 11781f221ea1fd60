"""Thruster identification from bench data, as in the paper's section 5.1.

A propulsion unit on a force/torque sensor is stepped through throttle levels up and down; the
rotor speed (e.g. 50 Hz) and thrust and reaction torque (e.g. 1000 Hz, or a 6.7 Hz load cell)
are recorded in a bench CSV file, an RCbenchmark/Tyto export, or summarised in a table of
steady points (:mod:`~tjff_ocp.thruster.bench`, formats in ``docs/thruster_identification.md``).
Force channels fast enough are low-pass filtered without phase lag
(:mod:`~tjff_ocp.thruster.filtering`), slower ones are averaged; the steady-state segments are
found (:mod:`~tjff_ocp.thruster.segments`), and thrust (and torque, when measured) are fitted
as quadratics in rotor speed, forward and reverse separately, with confidence intervals and the
MAPE of eq. 34 for throttle up and down (:mod:`~tjff_ocp.thruster.fit`). :func:`tjff_ocp.thruster.pipeline.identify`
chains the steps; :mod:`~tjff_ocp.thruster.report` writes the vehicle-file fragment, ``fit.json``
and the steady points; :mod:`~tjff_ocp.thruster.plots` draws Figs. 7-13;
:mod:`~tjff_ocp.thruster.cli` is the ``fit-thruster`` subcommand; :mod:`~tjff_ocp.thruster.synth`
generates synthetic bench recordings with a known truth.

Submodules are imported on use (``from tjff_ocp.thruster.pipeline import identify``) so that the
command line starts quickly.
"""
from __future__ import annotations

#: The media a propulsion unit is identified in (a vehicle file has one curve per medium).
MEDIA = ("water", "air")

__all__ = ["MEDIA"]
