"""Study files for the tests: written to tmp_path, pointing at the shipped specs in problems/."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ROOT / "problems" / "studies"


@pytest.fixture
def write_study(tmp_path):
    """Write a study file (text) into tmp_path and return its path."""
    def write(text: str, name: str = "study.yaml") -> Path:
        path = tmp_path / name
        path.write_text(text.replace("@STUDIES@", str(STUDIES)).replace("@PROBLEMS@", str(ROOT / "problems")))
        return path
    return write


#: An LQR design study (trim + LQR, no closed-loop run): 8 cases of ~0.2 s each.
LQR_STUDY = """
name: lqr_depths
base:
  kind: linearize
  spec: @PROBLEMS@/hover_underwater.yaml
  set: {closed_loop: null}
vary:
  method: grid
  parameters:
    - key: spec.trim.depth
      name: depth
      values: [0.5, 1.0, 1.5, 2.0]
    - key: spec.lqr.max_deviation.z_n
      name: z_dev
      values: [0.1, 0.2]
outputs: [trim_power, stability_margin, summary.trim.max_residual]
"""


@pytest.fixture
def lqr_study() -> str:
    """The text of an 8-case LQR design study."""
    return LQR_STUDY
