"""The verdict discipline's rules (``tjff_ocp.ident.acceptance``) on numbers."""
from __future__ import annotations

import numpy as np

from tjff_ocp.ident import acceptance


def test_a_shrunk_damping_the_record_does_not_determine_is_not_implausible():
    # blind seed 9 case 6: heave damping 0.013 +- 0.23 (nominal 0.163) with the depth held by the autopilot
    nom = 0.163
    assert acceptance.implausible(["dL_heave"], np.array([0.013]), {"dL_heave": nom}) == {"dL_heave": 0.013 / nom}
    assert acceptance.undetermined("dL_heave", 0.013 / nom, 0.013 + 1.96 * 0.23, nom)
    # determined (its interval stays below the plausible range nominal / 3): implausible
    assert not acceptance.undetermined("dL_heave", 0.013 / nom, 0.013 + 1.96 * 0.01, nom)
    # at the estimator's bound (nominal / 30): the data pushed it there, not excused
    assert not acceptance.undetermined("dL_heave", 1 / 30, 1.0, nom)
    # above the range: never excused, whatever its interval (a compensating damping grows)
    assert not acceptance.undetermined("dL_heave", 6.1, 100.0, nom)
    # inside the range: nothing to excuse; an effect's own parameter has no range
    assert not acceptance.undetermined("dL_heave", 1.0, 1.0, nom)
    assert not acceptance.undetermined("vc_n", 0.01, 1.0, 0.1)
    assert not acceptance.undetermined("dL_heave", 0.1, float("nan"), nom)
