"""The verdict discipline's rules (``tjff_ocp.ident.acceptance``) on numbers."""
from __future__ import annotations

import numpy as np

from tjff_ocp.ident import acceptance


def test_a_shrunk_damping_the_record_does_not_determine_is_not_implausible():
    # blind seed 9 case 6: heave damping 0.0312 +- 0.105 (nominal 0.391) with the depth held by the autopilot
    nom = 0.391
    assert acceptance.implausible(["dL_heave"], np.array([0.0312]), {"dL_heave": nom}) == {"dL_heave": 0.0312 / nom}
    assert acceptance.undetermined("dL_heave", 0.0312 / nom, 0.0312 + 1.96 * 0.105, nom)
    # determined (its interval stays below the plausible range nominal / 3 = 0.130): implausible
    assert not acceptance.undetermined("dL_heave", 0.0312 / nom, 0.0312 + 1.96 * 0.04, nom)
    # at the estimator's bound (nominal / 30): only if the interval reaches the nominal value itself
    # (0.013 +- 0.39 on a 60 s doublet record: yes; +- 0.1 reaches the range but not nominal: no)
    assert acceptance.undetermined("dL_heave", 1 / 30, 0.013 + 1.96 * 0.39, nom)
    assert not acceptance.undetermined("dL_heave", 1 / 30, 0.013 + 1.96 * 0.1, nom)
    # above the range: never excused, whatever its interval (a compensating damping grows)
    assert not acceptance.undetermined("dL_heave", 6.1, 100.0, nom)
    # inside the range: nothing to excuse; an effect's own parameter has no range; no interval: no excuse
    assert not acceptance.undetermined("dL_heave", 1.0, 1.0, nom)
    assert not acceptance.undetermined("vc_n", 0.01, 1.0, 0.1)
    assert not acceptance.undetermined("dL_heave", 0.1, float("nan"), nom)
