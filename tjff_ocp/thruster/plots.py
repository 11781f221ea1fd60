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

__all__ = ["plot_signals", "plot_fit", "plot_names", "save_plots"]

_COLORS = {"up": "tab:green", "down": "tab:orange", "rest": "0.6"}
_MARKERS = {"up": "^", "down": "v"}
_MAX_PLOT_POINTS = 200_000


def _shade(ax, ident: Identification) -> None:  # type: ignore[no-untyped-def]
    for s in ident.segments:
        if s.t_start != s.t_start:  # table rows have no times
            continue
        ax.axvspan(s.t_start, s.t_stop, color=_COLORS[s.direction], alpha=0.15, lw=0)


def plot_signals(ident: Identification) -> Figure:
    """Rotor speed, raw (blue) and used (red: filtered, or the native samples) thrust and torque.

    Parameters
    ----------
    ident
        Result of :func:`~tjff_ocp.thruster.pipeline.identify` on a time series.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ident.is_table:
        raise ValueError("a steady-point table has no time signals to plot")
    fig = Figure(figsize=(10, 8), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    t = ident.t
    stride = max(1, t.size // _MAX_PLOT_POINTS)
    axs[0].plot(ident.bench.t_omega, ident.bench.omega, ".", ms=2, color="tab:blue",
                label=f"speed sensor ({ident.bench.fs_omega:.3g} Hz)")
    axs[0].plot(t[::stride], ident.omega[::stride], "-", lw=0.8, color="k", label="on the detector grid")
    axs[0].set_ylabel("omega [rad/s]")
    for i, (ylabel, name) in enumerate((("thrust [N]", "thrust"), ("torque [N m]", "torque"))):
        ax = axs[i + 1]
        ch = ident.channels.get(name)
        ax.set_ylabel(ylabel)
        if ch is None:
            ax.text(0.5, 0.5, f"no {name} channel: {name} not identified", transform=ax.transAxes,
                    ha="center", va="center")
            continue
        st = max(1, ch.t_raw.size // _MAX_PLOT_POINTS)
        ax.plot(ch.t_raw[::st], ch.raw[::st], lw=0.4, color="tab:blue", marker="." if ch.design is None else "",
                ms=2, label=f"raw {name} ({ch.fs:.3g} Hz)")
        if ch.design is not None:
            su = max(1, ch.t.size // _MAX_PLOT_POINTS)
            ax.plot(ch.t[::su], ch.values[::su], lw=1.0, color="tab:red",
                    label=f"filtered ({ch.design.f_pass:g}/{ch.design.f_stop:g} Hz zero-phase)")
        for s in ident.segments:
            if s.direction != "rest":
                ax.hlines(getattr(s, name), s.t_start, s.t_stop, color="tab:red", lw=2.0)
    for ax in axs:
        _shade(ax, ident)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"Bench data ({ident.medium}): {Path(ident.bench.path).name}; shaded: steady segments "
                 "(green up, orange down, grey rest); red bars: segment means", fontsize=10)
    return fig


def plot_fit(ident: Identification, quantity: str) -> Figure:
    """Fitted curves (forward and reverse), confidence bands and steady points (up and down marked).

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
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax, axr = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    unit = "N" if quantity == "thrust" else "N m"
    for br, bf in ident.fits.items():
        fit = getattr(bf, quantity)
        if fit is None:
            continue
        segs = [s for s in ident.fit_segments if s.branch == br]
        w = np.array([s.omega for s in segs])
        y = np.array([getattr(s, quantity) for s in segs])
        d = np.array([s.direction for s in segs])
        wg = np.linspace(bf.omega_min, bf.omega_max, 200)
        c = fit.coef
        label = (f"{br} fit: {c[0]:.4g} w|w| {'-' if c[1] < 0 else '+'} {abs(c[1]):.3g} w "
                 f"{'-' if c[2] < 0 else '+'} {abs(c[2]):.3g}")
        ax.plot(wg, fit(wg), "k-" if br == "forward" else "b-", label=label)
        ax.fill_between(wg, fit(wg) - fit.band(wg), fit(wg) + fit.band(wg), color="k", alpha=0.12,
                        label=f"95% confidence band ({br})")
        for k in ("up", "down"):
            sel = d == k
            if not np.any(sel):
                continue
            m = bf.mape[quantity][k]
            ax.plot(w[sel], y[sel], _MARKERS[k], color=_COLORS[k], ms=6,
                    label=f"{br} steady, {k} (MAPE {m:.2f}%)")
            axr.plot(w[sel], 100.0 * (y[sel] - fit(w[sel])) / fit(w[sel]), _MARKERS[k], color=_COLORS[k])
            sub = bf.by_direction.get(k)
            if sub is not None and quantity in sub and len(bf.by_direction) == 2:   # hysteresis: both directions
                ax.plot(wg, sub[quantity](wg), "--", lw=0.8, color=_COLORS[k], label=f"fit of {br} {k} points only")
    ax.set_ylabel(f"{quantity} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    axr.axhline(0.0, color="k", lw=0.8)
    axr.set_ylabel("residual [%]")
    axr.set_xlabel("omega [rad/s]")
    axr.grid(alpha=0.3)
    status = "" if ident.ok else " (REFUSED)"
    ax.set_title(f"{ident.medium} {quantity} vs rotor speed{status}: {Path(ident.bench.path).name}", fontsize=10)
    return fig


def plot_names(ident: Identification) -> list[str]:
    """The PNG files :func:`save_plots` writes for this identification."""
    return ([] if ident.is_table else ["signals.png"]) + ["fit_thrust.png"] + \
        (["fit_torque.png"] if ident.has_torque else [])


def save_plots(ident: Identification, out_dir: str | Path) -> list[Path]:
    """Write ``signals.png`` (time series only), ``fit_thrust.png`` and ``fit_torque.png`` (with torque).

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    files = []
    makers = {"signals.png": plot_signals, "fit_thrust.png": lambda r: plot_fit(r, "thrust"),
              "fit_torque.png": lambda r: plot_fit(r, "torque")}
    for name in plot_names(ident):
        fig = makers[name](ident)
        path = out / name
        fig.savefig(path, dpi=110)
        files.append(path)
    return files
