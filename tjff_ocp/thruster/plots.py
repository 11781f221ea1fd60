"""Plots of a thruster identification, after the paper's Figs. 7-13.

* :func:`plot_signals`: rotor speed, raw and filtered thrust and torque against time with the
  steady segments shaded (Figs. 7-9).
* :func:`plot_fit`: fitted thrust or torque curve with its confidence band against the
  steady-state points, throttle up and down marked, and the relative residuals (Figs. 10-13).

Figures are drawn with matplotlib's non-interactive Agg canvas (no display needed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from tjff_ocp.thruster.pipeline import Identification

__all__ = ["plot_signals", "plot_fit", "save_plots"]

_COLORS = {"up": "tab:green", "down": "tab:orange", "rest": "0.6"}
_MARKERS = {"up": "^", "down": "v"}
_MAX_PLOT_POINTS = 200_000


def _shade(ax, ident: Identification) -> None:  # type: ignore[no-untyped-def]
    for s in ident.segments:
        ax.axvspan(s.t_start, s.t_stop, color=_COLORS[s.direction], alpha=0.15, lw=0)


def plot_signals(ident: Identification) -> Figure:
    """Rotor speed, raw (blue) and filtered (red) thrust and torque against time.

    Parameters
    ----------
    ident
        Result of :func:`~tjff_ocp.thruster.pipeline.identify`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(10, 8), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    t = ident.t
    stride = max(1, t.size // _MAX_PLOT_POINTS)
    axs[0].plot(ident.bench.t_omega, ident.bench.omega, ".", ms=2, color="tab:blue",
                label=f"speed sensor ({ident.bench.fs_omega:.0f} Hz)")
    axs[0].plot(t[::stride], ident.omega[::stride], "-", lw=0.8, color="k", label="resampled to force time base")
    axs[0].set_ylabel("omega [rad/s]")
    labels = (("thrust [N]", "thrust"), ("torque [N m]", "torque"))
    for i, (ylabel, name) in enumerate(labels):
        ax = axs[i + 1]
        ax.plot(t[::stride], ident.raw[i, ::stride], lw=0.4, color="tab:blue", label=f"raw {name}")
        ax.plot(t[::stride], ident.filtered[i, ::stride], lw=1.0, color="tab:red",
                label=f"filtered ({ident.design.f_pass:g}/{ident.design.f_stop:g} Hz zero-phase)")
        ax.set_ylabel(ylabel)
    for ax in axs:
        _shade(ax, ident)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"Bench data ({ident.medium}): {Path(ident.bench.path).name}; shaded: steady segments "
                 "(green up, orange down, grey rest)", fontsize=10)
    return fig


def plot_fit(ident: Identification, quantity: str) -> Figure:
    """Fitted curve, confidence band and steady-state points (up and down marked).

    Parameters
    ----------
    ident
        Result of :func:`~tjff_ocp.thruster.pipeline.identify`.
    quantity
        ``"thrust"`` or ``"torque"``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fit = getattr(ident.fit, quantity)
    segs = ident.fit_segments
    w = np.array([s.omega for s in segs])
    y = np.array([getattr(s, quantity) for s in segs])
    d = np.array([s.direction for s in segs])
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax, axr = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    wg = np.linspace(ident.fit.omega_min, ident.fit.omega_max, 200)
    c = fit.coef
    label = f"fit: {c[0]:.4g} w|w| {'-' if c[1] < 0 else '+'} {abs(c[1]):.3g} w {'-' if c[2] < 0 else '+'} {abs(c[2]):.3g}"
    ax.plot(wg, fit(wg), "k-", label=label)
    ax.fill_between(wg, fit(wg) - fit.band(wg), fit(wg) + fit.band(wg), color="k", alpha=0.12,
                    label="95% confidence band")
    for k in ("up", "down"):
        sel = d == k
        if not np.any(sel):
            continue
        m = ident.fit.mape[quantity][k]
        ax.plot(w[sel], y[sel], _MARKERS[k], color=_COLORS[k], ms=7, label=f"steady, throttle {k} (MAPE {m:.2f}%)")
        axr.plot(w[sel], 100.0 * (y[sel] - fit(w[sel])) / fit(w[sel]), _MARKERS[k], color=_COLORS[k])
        sub = ident.fit.by_direction.get(k)
        if sub is not None:
            ax.plot(wg, sub[quantity](wg), "--", lw=0.8, color=_COLORS[k], label=f"fit of {k} points only")
    unit = fit.unit
    ax.set_ylabel(f"{quantity} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    axr.axhline(0.0, color="k", lw=0.8)
    axr.set_ylabel("residual [%]")
    axr.set_xlabel("omega [rad/s]")
    axr.grid(alpha=0.3)
    status = "" if ident.fit.ok else " (REFUSED)"
    ax.set_title(f"{ident.medium} {quantity} vs rotor speed{status}", fontsize=10)
    return fig


def save_plots(ident: Identification, out_dir: str | Path) -> list[Path]:
    """Write ``signals.png``, ``fit_thrust.png`` and ``fit_torque.png`` into ``out_dir``.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    files = []
    for name, fig in (("signals.png", plot_signals(ident)), ("fit_thrust.png", plot_fit(ident, "thrust")),
                      ("fit_torque.png", plot_fit(ident, "torque"))):
        path = out / name
        fig.savefig(path, dpi=110)
        files.append(path)
    return files
