"""The cases of a study: grids, random draws and Latin-hypercube samples (``scipy.stats.qmc``).

Random and Latin-hypercube samples are drawn as points u in the unit cube (numpy's PCG64 or
``qmc.LatinHypercube`` with the study's seed) and mapped through each parameter's inverse CDF, so
the same seed always gives the same cases. A case's id is a hash of its parameter values.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np

from tjff_ocp.study.spec import Distribution, ParameterSpec, Study

__all__ = ["Case", "case_id", "make_cases", "inverse_cdf", "neighbour_order", "scaled_points"]


@dataclass(frozen=True)
class Case:
    """One case: its position in the study, its id (hash of the values) and the parameter values."""

    index: int
    case_id: str
    values: dict[str, float]


def case_id(values: dict[str, float]) -> str:
    """A 12-hex-digit id from the parameter values (names and values to 12 significant digits)."""
    text = json.dumps({k: float(f"{float(v):.12g}") for k, v in sorted(values.items())}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def inverse_cdf(dist: Distribution, u: np.ndarray, nominal: float | None) -> np.ndarray:
    """Map uniform samples ``u`` in (0, 1) through the distribution's inverse CDF."""
    from scipy import stats

    u = np.clip(np.asarray(u, float), 1e-12, 1 - 1e-12)
    if dist.kind == "uniform":
        return dist.min + (dist.max - dist.min) * u  # type: ignore[operator]
    if dist.kind == "normal":
        return stats.norm.ppf(u, loc=dist.mean, scale=dist.std)
    if dist.kind == "truncnormal":
        a, b = (dist.min - dist.mean) / dist.std, (dist.max - dist.mean) / dist.std  # type: ignore[operator]
        return stats.truncnorm.ppf(u, a, b, loc=dist.mean, scale=dist.std)
    # relative to the nominal value
    frac = float(dist.percent) / 100.0  # type: ignore[arg-type]
    s = 2 * u - 1 if dist.shape == "uniform" else stats.norm.ppf(u)
    return float(nominal) * (1 + frac * s)  # type: ignore[arg-type]


def _grid_values(p: ParameterSpec) -> list[float]:
    if p.values is not None:
        return [float(v) for v in p.values]
    assert p.range is not None
    return [float(v) for v in np.linspace(p.range.min, p.range.max, p.range.steps)]


def make_cases(study: Study) -> list[Case]:
    """Every case of the study, in a fixed order (grids: the last parameter varies fastest)."""
    vary = study.spec.vary
    params = study.parameters
    cols = [p.column for p in params]
    if vary.method == "grid":
        rows = [dict(zip(cols, combo)) for combo in itertools.product(*[_grid_values(p) for p in params])]
    else:
        n, d = int(vary.samples), len(params)  # type: ignore[arg-type]
        if vary.method == "lhs":
            from scipy.stats import qmc

            u = qmc.LatinHypercube(d=d, seed=np.random.default_rng(vary.seed)).random(n)
        else:
            u = np.random.default_rng(vary.seed).random((n, d))
        cols_v = [inverse_cdf(p.distribution, u[:, j], study.nominal.get(p.column))  # type: ignore[arg-type]
                  for j, p in enumerate(params)]
        rows = [{c: float(cols_v[j][i]) for j, c in enumerate(cols)} for i in range(n)]
    cases, seen = [], set()
    for i, values in enumerate(rows):
        cid = case_id(values)
        if cid in seen:          # a grid that lists a value twice: one case
            continue
        seen.add(cid)
        cases.append(Case(index=i, case_id=cid, values=values))
    return cases


def scaled_points(cases: list[Case], columns: list[str]) -> np.ndarray:
    """Case parameter values scaled to [0, 1] per column over the study, (n_cases, n_params)."""
    X = np.array([[c.values[k] for k in columns] for c in cases], float).reshape(len(cases), len(columns))
    lo, hi = X.min(axis=0), X.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return (X - lo) / span


def neighbour_order(points: np.ndarray) -> list[int]:
    """A greedy nearest-neighbour path through the points, starting at the first one (so each case
    is run soon after a close neighbour, whose solution can warm-start it)."""
    n = points.shape[0]
    if n == 0:
        return []
    if n > 5000:
        return list(range(n))
    left = np.ones(n, bool)
    order = [0]
    left[0] = False
    for _ in range(n - 1):
        d = np.linalg.norm(points - points[order[-1]], axis=1)
        d[~left] = np.inf
        # ties broken by the original order (np.argmin takes the first)
        k = int(np.argmin(d))
        order.append(k)
        left[k] = False
    return order
