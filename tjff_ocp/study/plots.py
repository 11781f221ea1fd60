"""Plots from a study's results table: 1-D and 2-D responses, success-rate maps, histograms.

Failed cases never pass for results: a response plot draws only the successful cases' values and
marks the failed ones (red crosses); a success-rate map shows the share of successful cases per
grid cell (grids) or per bin (sampled parameters), with the count of cases in each.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tjff_ocp.study.results import read_results, read_units
from tjff_ocp.study.spec import PlotSpec, Study

__all__ = ["plot_study", "default_plots", "plot_response_1d", "plot_response_2d", "plot_success_map",
           "plot_histogram"]


def _label(name: str, units: dict[str, str]) -> str:
    u = units.get(name, "")
    return f"{name} [{u}]" if u else name


def _numeric_outputs(study: Study, table: dict[str, np.ndarray]) -> list[str]:
    return [o for o in study.spec.outputs if o in table and table[o].dtype.kind == "f"
            and np.isfinite(table[o]).any()]


def default_plots(study: Study, table: dict[str, np.ndarray]) -> list[PlotSpec]:
    """Plots chosen from the varied parameters: 1-D responses for one parameter, 2-D maps and a
    success-rate map over the first two, histograms for Monte-Carlo samples."""
    params = [p.column for p in study.parameters]
    outs = _numeric_outputs(study, table)[:6]
    plots: list[PlotSpec] = []
    if study.spec.vary.method == "grid":
        if len(params) == 1:
            plots += [PlotSpec(kind="response", x=params[0], z=o) for o in outs]
            plots.append(PlotSpec(kind="success", x=params[0]))
        else:
            plots += [PlotSpec(kind="response", x=params[0], y=params[1], z=o) for o in outs]
            plots.append(PlotSpec(kind="success", x=params[0], y=params[1]))
    else:
        plots += [PlotSpec(kind="histogram", x=o) for o in outs]
        if len(params) >= 2:
            plots.append(PlotSpec(kind="success", x=params[0], y=params[1]))
        plots.append(PlotSpec(kind="success", x=params[0]))
    return plots


def plot_study(out: str | Path, study: Study) -> list[Path]:
    """Draw the study's plots (its ``plots`` list, or :func:`default_plots`) into ``out``; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    table = read_results(out)
    units = read_units(out)
    specs = study.spec.plots if study.spec.plots is not None else default_plots(study, table)
    grid = study.spec.vary.method == "grid"
    files = []
    for ps in specs:
        for col in (ps.x, ps.y, ps.z):
            if col is not None and col not in table:
                raise KeyError(f"plots: no column {col!r} in the results (columns: {', '.join(table)})")
        if ps.kind == "histogram":
            files.append(plot_histogram(table, ps.x, units, out / f"hist_{_safe(ps.x)}.png"))
        elif ps.kind == "success":
            tag = _safe(ps.x) + (f"_{_safe(ps.y)}" if ps.y else "")
            files.append(plot_success_map(table, ps.x, ps.y, units, out / f"success_{tag}.png", grid, ps.bins))
        elif ps.y is None:
            files.append(plot_response_1d(table, ps.x, ps.z or "", units, out / f"{_safe(ps.z)}_vs_{_safe(ps.x)}.png"))
        else:
            files.append(plot_response_2d(table, ps.x, ps.y, ps.z or "", units,
                                          out / f"{_safe(ps.z)}_over_{_safe(ps.x)}_{_safe(ps.y)}.png", grid))
    return files


def _safe(name: str | None) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(name))


def plot_response_1d(table, x: str, z: str, units, path: Path) -> Path:
    """``z`` over one parameter: successful cases joined, failed ones as red crosses at the bottom."""
    import matplotlib.pyplot as plt

    ok = table["success"]
    xs, zs = table[x], table[z]
    o = np.argsort(xs)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    m = ok[o] & np.isfinite(zs[o])
    ax.plot(xs[o][m], zs[o][m], "o-", color="k", label="successful")
    if (~ok).any():
        lo = np.nanmin(zs[ok]) if ok.any() and np.isfinite(zs[ok]).any() else 0.0
        ax.plot(xs[~ok], np.full((~ok).sum(), lo), "x", color="tab:red", ms=9, mew=2, label="failed")
    ax.set_xlabel(_label(x, units))
    ax.set_ylabel(_label(z, units))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{z} over {x} ({int(ok.sum())} of {ok.size} cases successful)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cells(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique grid values and the cell edges around them."""
    u = np.unique(v)
    if u.size == 1:
        return u, np.array([u[0] - 0.5, u[0] + 0.5])
    mid = 0.5 * (u[1:] + u[:-1])
    return u, np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])


def plot_response_2d(table, x: str, y: str, z: str, units, path: Path, grid: bool = True) -> Path:
    """``z`` over two parameters: a cell map on a grid (failed cells hatched), else a coloured scatter."""
    import matplotlib.pyplot as plt

    ok = table["success"]
    xs, ys, zs = table[x], table[y], np.where(table["success"], table[z], np.nan)
    fig, ax = plt.subplots(figsize=(7, 5))
    if grid:
        ux, ex = _cells(xs)
        uy, ey = _cells(ys)
        Z = np.full((uy.size, ux.size), np.nan)
        F = np.full((uy.size, ux.size), "", dtype=object)
        for xi, yi, zi, oki, st in zip(xs, ys, zs, ok, table["status"]):
            i, j = int(np.searchsorted(uy, yi)), int(np.searchsorted(ux, xi))
            Z[i, j] = zi if oki else np.nan
            if not oki:
                F[i, j] = str(st)
        mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(Z), cmap="viridis", shading="flat")
        for i in range(uy.size):
            for j in range(ux.size):
                if np.isfinite(Z[i, j]):
                    ax.text(ux[j], uy[i], f"{Z[i, j]:.3g}", ha="center", va="center", fontsize=8, color="w")
                elif F[i, j]:
                    ax.text(ux[j], uy[i], F[i, j], ha="center", va="center", fontsize=8, color="tab:red")
    else:
        mesh = ax.scatter(xs[ok], ys[ok], c=zs[ok], cmap="viridis", s=30)
        ax.plot(xs[~ok], ys[~ok], "x", color="tab:red", ms=8, mew=2, label="failed")
        if (~ok).any():
            ax.legend(fontsize=8)
    fig.colorbar(mesh, ax=ax, label=_label(z, units))
    ax.set_xlabel(_label(x, units))
    ax.set_ylabel(_label(y, units))
    ax.set_title(f"{z} ({int(ok.sum())} of {ok.size} cases successful)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_success_map(table, x: str, y: str | None, units, path: Path, grid: bool = True, bins: int = 6) -> Path:
    """Share of successful cases per grid cell (or bin of sampled values), over one or two parameters."""
    import matplotlib.pyplot as plt

    ok = table["success"].astype(float)
    xs = table[x]
    fig, ax = plt.subplots(figsize=(7, 5 if y else 4))

    def edges(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if grid:
            u, e = _cells(v)
            return np.searchsorted(u, v), e
        e = np.linspace(np.nanmin(v), np.nanmax(v), bins + 1)
        if e[0] == e[-1]:
            e = np.array([e[0] - 0.5, e[0] + 0.5])
        return np.clip(np.searchsorted(e, v, side="right") - 1, 0, e.size - 2), e

    ix, ex = edges(xs)
    if y is None:
        n = np.bincount(ix, minlength=ex.size - 1)
        s = np.bincount(ix, weights=ok, minlength=ex.size - 1)
        rate = np.where(n > 0, s / np.maximum(n, 1), np.nan)
        ax.bar(0.5 * (ex[1:] + ex[:-1]), rate, width=0.9 * np.diff(ex), color="tab:green", alpha=0.7)
        for c, r, k in zip(0.5 * (ex[1:] + ex[:-1]), rate, n):
            if k:
                ax.text(c, min(r, 0.95) + 0.02, f"{r:.0%} of {k}", ha="center", fontsize=8)
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("success rate [-]")
    else:
        iy, ey = edges(table[y])
        shape = (ey.size - 1, ex.size - 1)
        n = np.zeros(shape)
        s = np.zeros(shape)
        np.add.at(n, (iy, ix), 1)
        np.add.at(s, (iy, ix), ok)
        rate = np.where(n > 0, s / np.maximum(n, 1), np.nan)
        mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(rate), cmap="RdYlGn", vmin=0, vmax=1, shading="flat")
        fig.colorbar(mesh, ax=ax, label="success rate [-]")
        for i in range(shape[0]):
            for j in range(shape[1]):
                if n[i, j]:
                    ax.text(0.5 * (ex[j] + ex[j + 1]), 0.5 * (ey[i] + ey[i + 1]), f"{rate[i, j]:.0%}\n({int(n[i, j])})",
                            ha="center", va="center", fontsize=8)
        ax.set_ylabel(_label(y, units))
    ax.set_xlabel(_label(x, units))
    ax.set_title(f"success rate: {int(ok.sum())} of {ok.size} cases ({ok.mean():.0%})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_histogram(table, z: str, units, path: Path) -> Path:
    """Histogram of an output over the successful cases, with its 5, 50 and 95 % quantiles."""
    import matplotlib.pyplot as plt

    v = table[z][table["success"]]
    v = v[np.isfinite(v)]
    fig, ax = plt.subplots(figsize=(7, 4))
    if v.size:
        ax.hist(v, bins=max(5, min(30, v.size // 3)), color="tab:blue", alpha=0.7)
        for q, ls in zip(np.quantile(v, [0.05, 0.5, 0.95]), (":", "-", ":")):
            ax.axvline(q, color="k", ls=ls, lw=1)
        ax.set_title(f"{z}: median {np.median(v):.3g}, 5-95 % [{np.quantile(v, 0.05):.3g}, "
                     f"{np.quantile(v, 0.95):.3g}] over {v.size} successful cases")
    else:
        ax.set_title(f"{z}: no successful case")
    ax.set_xlabel(_label(z, units))
    ax.set_ylabel("cases")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
